"""Observation likelihood: edge association, eq. 5 constants, flow targets, and the fused kernel's
gradient and Gauss-Newton Hessian against finite differences and a plain numpy implementation (likelihood_reference.py)."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
import skimage.data

from likelihood_reference import reference_observation
from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at
from tracker.features import FeatureConfig, FeatureExtractor
from tracker.likelihood import (
    NodeState, ObservationLikelihood, ObservationParams, PhotometricTemplates, _AssociationMemo, dof_structure,
    flow_targets, lk_flow_targets, node_state, part_flow_targets, photometric_templates, with_aperture,
)
from tracker.robust import make_potential
from tracker.skeleton import skeleton
from tracker.visibility import NodeLabel, view_nodes

SIZE = (640, 480)


@pytest.fixture(scope="module")
def scene():
    """body34 in front of a real photograph, a camera 3.5 m away, features with a known flow."""
    model = BodyModel(skeleton("body34"), nodes_total=1000)
    K = intrinsics_from_fovy(np.deg2rad(45), SIZE)
    cam = Camera(K, look_at(np.array([3.5, 0.6, 1.1]), np.array([0.0, 0.0, 0.9])), SIZE)
    rng = np.random.default_rng(7)
    lo, hi = model.lower, model.upper
    q = np.zeros(model.ndof)
    q[2] = 0.93
    lim = np.isfinite(lo)
    q[lim] = np.clip(rng.normal(0, 0.25, lim.sum()), lo[lim], hi[lim])
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = cv2.warpAffine(photo, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    feats = FeatureExtractor(image_size=SIZE).extract(photo, moved)
    return model, cam, q, feats


def state_at(model, cam, q, labels=None):
    pose = model.forward(q)
    view = view_nodes(model, pose, cam)
    st = node_state(view, pose, model.node_body, cam)
    return st if labels is None else replace(st, labels=labels)


def make_likelihood(model, cam, feats, q_prev=None, name="lorentzian", motion="flow", outliers="reject",
                    aperture=0.0, **kw):
    params = ObservationParams(make_potential(name, 4.0, 1.0), **kw)
    flow = photometric = None
    if q_prev is not None:
        prev = state_at(model, cam, q_prev)
        if "flow" in motion:
            flow = flow_targets(cam, feats, prev.positions, prev.labels, outliers=outliers)
            if aperture:
                flow = with_aperture(flow, cam, feats, prev.positions, prev.labels, window_px=7, noise=aperture,
                                     sigma_px=params.flow_sigma or 4.0)
        if "photometric" in motion:
            photometric = photometric_templates(cam, feats, prev.positions, prev.labels)
    return ObservationLikelihood(cam, feats, model.tree.ancestor, params, flow, photometric)


def fd_gradient(f, x, h=1e-6):
    g = np.zeros_like(x)
    for d in range(len(x)):
        e = np.zeros_like(x)
        e[d] = h
        g[d] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def test_dof_structure_of_a_chain_and_a_fork():
    # bodies: 0 root, 1 child of 0, 2 child of 0; DOFs: d0 on body 0, d1 on body 1, d2 on body 2
    anc = np.array([[1, 0, 0], [1, 1, 0], [1, 0, 1]], dtype=bool)
    s = dof_structure(anc)
    assert s.pair_set[0, 1] == s.dof_set[1] and s.pair_set[1, 0] == s.dof_set[1]
    assert s.pair_set[0, 0] == s.dof_set[0] and s.pair_set[1, 2] == -1
    with pytest.raises(ValueError):
        dof_structure(np.array([[1, 0], [1, 1], [0, 1]], dtype=bool))


@pytest.mark.parametrize("motion", ["flow", "photometric", "flow+photometric", "flow weighted", "flow aperture"])
@pytest.mark.parametrize("name", ["lorentzian", "leclerc", "gaussian"])
def test_gradient_matches_finite_differences_with_fixed_matches(scene, name, motion):
    model, cam, q, feats = scene
    motion, _, rule = motion.partition(" ")
    lik = make_likelihood(model, cam, feats, q_prev=q - 0.01, name=name, motion=motion,
                          outliers="reject" if rule in ("", "aperture") else rule, aperture=40.0 if rule == "aperture" else 0.0)
    st0 = state_at(model, cam, q)
    assoc = lik.associate(st0)
    assert assoc.n_match.sum() > 50, "the photograph should give many edge matches"
    assert (lik.flow or lik.photometric).valid.sum() > 100
    f0, g, H = lik.evaluate(st0, assoc)

    def fixed(x):
        return lik.evaluate(state_at(model, cam, x, st0.labels), assoc, derivs=False)

    assert fixed(q) == pytest.approx(f0)
    np.testing.assert_allclose(g, fd_gradient(fixed, q), rtol=1e-5, atol=1e-8 * np.abs(g).max())
    np.testing.assert_allclose(H, H.T)
    assert np.linalg.eigvalsh(H).min() > -1e-10 * np.abs(H).max()


def test_gauss_newton_hessian_is_exact_at_zero_residual(scene):
    """With every residual zero at q (matches and flow targets at the projections), the
    fixed-association cost is locally quadratic with Hessian J^T W J: compare with finite differences."""
    model, cam, q, feats = scene
    lik = make_likelihood(model, cam, feats, q_prev=q)
    st0 = state_at(model, cam, q)
    assoc = lik.associate(st0)
    uv = st0.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    assoc.fused_uv[:] = uv
    lik.flow.target[:] = uv
    f0, g, H = lik.evaluate(st0, assoc)
    np.testing.assert_allclose(g, 0.0, atol=1e-12)

    def grad(x):
        return lik.evaluate(state_at(model, cam, x, st0.labels), assoc)[1]

    h = 1e-6
    H_fd = np.stack([(grad(q + h * e) - grad(q - h * e)) / (2 * h) for e in np.eye(len(q))])
    np.testing.assert_allclose(H, H_fd, rtol=1e-4, atol=1e-6 * np.abs(H).max())


def test_second_order_hessian_is_weaker_for_outliers(scene):
    model, cam, q, feats = scene
    st = state_at(model, cam, q)
    irls = make_likelihood(model, cam, feats, q_prev=q - 0.02)
    second = make_likelihood(model, cam, feats, q_prev=q - 0.02, second_order_hessian=True)
    _, _, H1 = irls.cost_grad_hess(st)
    _, _, H2 = second.cost_grad_hess(st)
    assert np.linalg.eigvalsh(H1 - H2).min() > -1e-10 * np.abs(H1).max()  # H1 - H2 is PSD
    assert not np.allclose(H1, H2)
    ls = [make_likelihood(model, cam, feats, q_prev=q - 0.02, name="gaussian", second_order_hessian=s) for s in (0, 1)]
    np.testing.assert_allclose(ls[0].cost_grad_hess(st)[2], ls[1].cost_grad_hess(st)[2])


def test_kernel_agrees_with_numpy_reference(scene):
    model, cam, q, feats = scene
    for q_prev, name, motion, outliers in ((q - 0.01, "lorentzian", "flow", "reject"),
                                           (None, "leclerc", "flow", "reject"),
                                           (q - 0.01, "lorentzian", "photometric", "reject"),
                                           (q - 0.02, "leclerc", "flow+photometric", "reject"),
                                           (q - 0.02, "lorentzian", "flow", "weighted"),
                                           (q - 0.02, "leclerc", "flow", "weighted"),
                                           (q - 0.02, "lorentzian", "flow", "aperture"),
                                           (q - 0.02, "leclerc", "flow", "aperture")):
        lik = make_likelihood(model, cam, feats, q_prev=q_prev, name=name, motion=motion,
                              outliers="reject" if outliers == "aperture" else outliers,
                              aperture=40.0 if outliers == "aperture" else 0.0, second_order_hessian=name == "leclerc")
        if outliers == "aperture":
            w = lik.flow.whiten[lik.flow.valid]
            assert (np.abs(w[:, 1]) > 0.01).mean() > 0.5 and w[:, 0].min() < 0.9   # not the identity
        st = state_at(model, cam, q)
        f, g, H = lik.cost_grad_hess(st)
        fr, gr, Hr = reference_observation(lik, st, model.tree.ancestor)
        assert f == pytest.approx(fr, rel=1e-9)
        np.testing.assert_allclose(g, gr, rtol=1e-7, atol=1e-9 * np.abs(gr).max())
        np.testing.assert_allclose(H, Hr, rtol=1e-7, atol=1e-9 * np.abs(Hr).max())
        assert lik.cost(st) == pytest.approx(f, rel=1e-12)


def test_eq5_constants_for_unmatched_nodes(scene):
    model, cam, q, feats = scene
    lik = make_likelihood(model, cam, feats, k_occ=1.7)
    st = state_at(model, cam, q)
    n = len(st.labels)
    for label, expected in ((NodeLabel.BACK_FACING, 1.0), (NodeLabel.OCCLUDED, 1.7), (NodeLabel.VISIBLE, 1.0)):
        # normalised by N nu: every node back-facing costs 1, every node occluded costs k_occ, and
        # visible interior nodes without flow (no previous frame here) cost nu like hidden ones
        assert lik.cost(replace(st, labels=np.full(n, label, np.int8))) == pytest.approx(expected)
    half = make_likelihood(model, cam, feats, k_occ=1.7, k_unmeasured=0.5)
    assert half.cost(replace(st, labels=np.full(n, NodeLabel.VISIBLE, np.int8))) == pytest.approx(0.5)
    assert half.unmeasured_cost == pytest.approx(0.5)


def test_occluded_nodes_out_of_view_cost_at_least_nu(scene):
    """A hidden node costs k_occ only where the camera looks: behind the camera or off the image it
    costs max(k_occ, 1) nu, so a cheap occlusion cost never makes moving the body out of view pay."""
    model, cam, q, feats = scene
    behind = q.copy()
    behind[:3] = 2 * cam.center_world - q[:3]  # the root mirrored through the camera centre
    aside = q.copy()
    aside[1] += 5.0  # in front of the camera, far outside its 45 degree field of view
    st, st_behind, st_aside = (state_at(model, cam, x) for x in (q, behind, aside))
    assert np.all(st_behind.labels == NodeLabel.OCCLUDED)
    occluded = np.full(len(st.labels), NodeLabel.OCCLUDED, np.int8)
    for k_occ, out_of_view in ((0.4, 1.0), (1.7, 1.7)):
        lik = make_likelihood(model, cam, feats, k_occ=k_occ)
        assert lik.cost(replace(st, labels=occluded)) == pytest.approx(k_occ)
        assert lik.cost(st_behind) == pytest.approx(out_of_view)
        assert lik.cost(replace(st_aside, labels=occluded)) == pytest.approx(out_of_view)
        assert lik.breakdown(st_behind, lik.associate(st_behind)).as_dict()["off_image"] == pytest.approx(out_of_view)


def test_breakdown_splits_the_cost_by_term(scene):
    model, cam, q, feats = scene
    lik = make_likelihood(model, cam, feats, q_prev=q)
    st = state_at(model, cam, q)
    b = lik.breakdown(st, lik.associate(st))
    assert b.total == pytest.approx(lik.cost(st)) and b.cost.sum() == pytest.approx(b.total)
    d, n = b.as_dict(), len(st.labels)
    assert b.count.sum() == n
    assert d["back_facing"] == pytest.approx(np.sum(st.labels == NodeLabel.BACK_FACING) / n)
    assert d["occluded"] == pytest.approx(1.2 * np.sum(st.labels == NodeLabel.OCCLUDED) / n)
    assert b.count[0] + b.count[5] + b.count[4] >= np.sum(st.labels == NodeLabel.CONTOUR)
    assert d["flow"] > 0 and d["edge"] > 0


def _single_node_scene(step_cols, k_motion=0.3):
    """One contour node at the image centre with its normal along +x, facing vertical step edges."""
    w, h = SIZE
    img = np.full((h, w, 3), 40, np.uint8)
    for c in step_cols:
        img[:, c:] = 255 - img[:, c:]
    K = intrinsics_from_fovy(np.deg2rad(45), SIZE)
    cam = Camera(K, np.eye(4), SIZE)
    feats = FeatureExtractor(image_size=SIZE).extract(None, img)
    anc = np.ones((1, 1), bool)
    lik = ObservationLikelihood(cam, feats, anc, ObservationParams(make_potential("gaussian", 2.0, 1.0),
                                                                    k_motion=k_motion))
    st = NodeState(np.array([[0.0, 0.0, 3.0]]), np.array([[1.0, 0.0, 0.0]]), np.zeros(1, np.int64),
                   np.array([NodeLabel.CONTOUR], np.int8), np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)),
                   np.array([False]))
    return lik, st, K


def test_every_edge_in_the_window_is_matched():
    cx = (SIZE[0] - 1) / 2
    lik, st, K = _single_node_scene([int(cx) + 6, int(cx) - 9])
    assoc = lik.associate(st)
    assert assoc.n_match[0] == 2
    np.testing.assert_allclose(assoc.match_nrm[0], [1.0, 0.0], atol=1e-12)
    found = np.sort(assoc.match_uv[0, :2, 0])
    # the step between columns c-1 and c has its edge at c - 0.5
    np.testing.assert_allclose(found, [int(cx) - 9.5, int(cx) + 5.5], atol=0.3)
    np.testing.assert_allclose(assoc.match_uv[0, :2, 1], K[1, 2], atol=1e-9)
    # no motion evidence (first frame): W = 1 - k everywhere
    np.testing.assert_allclose(assoc.match_w[0, :2], 0.7, atol=1e-6)
    # probabilistic fusion (sigma 2 px): the nearer edge dominates, the farther one pulls a little
    d = found - cx
    p = np.exp(-0.5 * d**2 / 4.0)
    target = cx + np.sum(p * d) / p.sum()
    assert found[1] - 0.05 < target < found[1] - 1e-3
    np.testing.assert_allclose(assoc.fused_uv[0], [target, K[1, 2]], atol=1e-9)
    assert assoc.fused_w[0] == pytest.approx(0.7, abs=1e-6)
    # cost: one Gaussian term 0.5 nu/sigma^2 * W * r^2 for the fused residual (N = 1, nu = 1)
    r = cx - target
    assert lik.evaluate(st, assoc, derivs=False) == pytest.approx(0.5 * 0.7 * r**2 / 4.0, rel=1e-6)


def test_clutter_beside_a_matched_edge_adds_no_cost():
    """Extra edges on a search line change the fused target a little, not the number of terms:
    the cost of a node sitting on an edge stays small however many clutter edges share its line."""
    cx = (SIZE[0] - 1) / 2
    lik1, st, _ = _single_node_scene([int(cx) + 1])
    lik4, _, _ = _single_node_scene([int(cx) + 1, int(cx) + 8, int(cx) - 7, int(cx) + 12])
    assert lik4.associate(st).n_match[0] == 4
    assert lik4.cost(st) < 2.0 * lik1.cost(st) + 0.05
    assert lik4.cost(st) < lik4.unmeasured_cost / 10


def test_edges_outside_the_window_are_not_matched():
    cx = (SIZE[0] - 1) / 2
    lik, st, _ = _single_node_scene([int(cx) + 25])
    assoc = lik.associate(st)
    assert assoc.n_match[0] == 0
    assert lik.cost(st) == pytest.approx(1.0)  # unmeasured: nu, normalised by N nu (N = 1)


def test_flow_targets_follow_a_known_translation(scene):
    model, cam, q, feats = scene
    prev = state_at(model, cam, q)
    ft = flow_targets(cam, feats, prev.positions, prev.labels, outliers="reject")
    uv = prev.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    assert ft.valid.sum() > 0.3 * len(uv)
    assert not ft.valid[prev.labels == NodeLabel.BACK_FACING].any()
    shift = ft.target[ft.valid] - uv[ft.valid]
    assert np.median(np.abs(shift - [2.0, 1.0])) < 0.1


def test_part_flow_targets_follow_a_known_translation_and_need_the_grey_images(scene):
    """Every part of the model in front of the photograph moved by (2, 1) px is matched by that motion;
    only nodes seen at the previous pose get a target, as with the dense flow."""
    model, cam, q, feats = scene
    prev = state_at(model, cam, q)
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = cv2.warpAffine(photo, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    grey = FeatureExtractor(FeatureConfig(grey=True), SIZE).extract(photo, moved)
    ft = part_flow_targets(cam, grey, prev.positions, prev.labels, model.node_body)
    seen = flow_targets(cam, feats, prev.positions, prev.labels, outliers="robust").valid
    uv = prev.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    assert ft.valid.sum() > 0.5 * seen.sum()
    assert not (ft.valid & ~seen).any()
    assert not ft.extra_var.any()
    err = np.linalg.norm(ft.target[ft.valid] - uv[ft.valid] - [2.0, 1.0], axis=1)
    assert np.median(err) < 0.2
    # Beside the dense flow: every node the dense flow measures keeps a target (its own or its
    # part's match), and the matches found are as good.
    reject = flow_targets(cam, grey, prev.positions, prev.labels, outliers="reject")
    fallback = (flow_targets(cam, grey, prev.positions, prev.labels, outliers="robust"), reject)
    both = part_flow_targets(cam, grey, prev.positions, prev.labels, model.node_body, fallback=fallback)
    assert both.valid[reject.valid].all()
    err = np.linalg.norm(both.target[both.valid] - uv[both.valid] - [2.0, 1.0], axis=1)
    assert np.median(err) < 0.2
    with pytest.raises(ValueError, match="grey"):
        part_flow_targets(cam, feats, prev.positions, prev.labels, model.node_body)


def _grey_pair(prev_rgb, rgb):
    """Features of rgb after prev_rgb with both unsmoothed grey images kept."""
    return FeatureExtractor(FeatureConfig(point_tracks=True), SIZE).extract(prev_rgb, rgb)


def _nodes_at(cam, uv, depth=3.0):
    """(n, 3) camera-frame points at `depth` metres that project to pixels uv (n, 2), all VISIBLE."""
    rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(cam.K).T
    return rays * depth, np.full(len(uv), NodeLabel.VISIBLE, dtype=np.int8)


def test_lk_flow_targets_follow_a_known_translation_and_need_the_point_tracks(scene):
    model, cam, q, feats = scene
    prev = state_at(model, cam, q)
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    moved = cv2.warpAffine(photo, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    grey = _grey_pair(photo, moved)
    ft = lk_flow_targets(cam, grey, prev.positions, prev.labels, outliers="reject", window_px=7, fb_threshold_px=1.0)
    seen = flow_targets(cam, feats, prev.positions, prev.labels, outliers="robust").valid
    uv = prev.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    assert ft.valid.sum() > 0.6 * seen.sum()     # not on the photograph's flat patches
    assert not (ft.valid & ~seen).any()
    assert not ft.extra_var.any()
    err = np.linalg.norm(ft.target[ft.valid] - uv[ft.valid] - [2.0, 1.0], axis=1)
    assert np.median(err) < 0.05
    no_tracks = FeatureExtractor(FeatureConfig(point_tracks=False), SIZE).extract(photo, moved)
    with pytest.raises(ValueError, match="point_tracks"):
        lk_flow_targets(cam, no_tracks, prev.positions, prev.labels, outliers="reject", window_px=7, fb_threshold_px=1.0)
    with pytest.raises(ValueError, match="outliers"):
        lk_flow_targets(cam, grey, prev.positions, prev.labels, outliers="drop", window_px=7, fb_threshold_px=1.0)


def test_aperture_weighting_frees_the_motion_along_stripes_only(scene):
    """On horizontal stripes a window constrains only vertical motion: with_aperture's W is about
    diag(0, 1) there; on the photograph both directions keep most of their weight; noise -> 0
    gives back eq. 9's isotropic residual; targets without a valid measurement keep W = I."""
    _, cam, _, feats = scene
    y = np.arange(SIZE[1], dtype=float)[:, None]
    grey = np.repeat(np.clip(128 + 60 * np.sin(2 * np.pi * y / 8), 0, 255).astype(np.uint8), SIZE[0], axis=1)
    stripes = np.repeat(grey[..., None], 3, axis=2)
    striped = _grey_pair(stripes, stripes)
    rng = np.random.default_rng(3)
    uv = rng.uniform([40, 40], [SIZE[0] - 40, SIZE[1] - 40], (200, 2))
    pos, labels = _nodes_at(cam, uv)
    base = lk_flow_targets(cam, striped, pos, labels, outliers="robust", window_px=7, fb_threshold_px=1.0)
    targets = replace(base, valid=np.arange(200) % 4 != 0)
    w = with_aperture(targets, cam, striped, pos, labels, window_px=7, noise=5.0, sigma_px=1.0).whiten
    on = targets.valid
    assert np.all(w[on, 0] < 0.05) and np.all(np.abs(w[on, 1]) < 0.05) and np.all(w[on, 2] > 0.7)
    np.testing.assert_array_equal(w[~on], np.tile([1.0, 0.0, 1.0], ((~on).sum(), 1)))
    photo = with_aperture(targets, cam, feats, pos, labels, window_px=7, noise=15.0, sigma_px=1.0).whiten
    # Each pixel's weight is memoised on the frame pair: weights asked for part of the nodes first
    # leave the later full answer as a fresh pair's.
    rgb = cv2.resize(skimage.data.astronaut(), SIZE)
    first, fresh = _grey_pair(rgb, rgb), _grey_pair(rgb, rgb)
    kw = dict(window_px=7, noise=15.0, sigma_px=1.0)
    with_aperture(replace(targets, valid=on & (np.arange(200) < 100)), cam, first, pos, labels, **kw)
    np.testing.assert_array_equal(with_aperture(targets, cam, first, pos, labels, **kw).whiten,
                                  with_aperture(targets, cam, fresh, pos, labels, **kw).whiten)
    eig = np.linalg.eigvalsh(np.stack([np.stack([photo[:, 0], photo[:, 1]], -1),
                                       np.stack([photo[:, 1], photo[:, 2]], -1)], -2)[on])
    assert np.median(eig[:, 0]) > 0.3 and np.all(eig <= 1.0 + 1e-12)
    faint = with_aperture(targets, cam, feats, pos, labels, window_px=7, noise=1e-6, sigma_px=1.0).whiten
    np.testing.assert_allclose(faint[on][eig[:, 0] > 1e-3], np.tile([1.0, 0.0, 1.0], (int((eig[:, 0] > 1e-3).sum()), 1)),
                               atol=1e-6)
    with pytest.raises(ValueError, match="noise"):
        with_aperture(targets, cam, feats, pos, labels, window_px=7, noise=0.0, sigma_px=1.0)


def _strip_frames(rng, x0, shift, flat=None):
    """Two frames of a 14 px wide textured strip at x0 that moves `shift` px right over a still
    textured background; flat: None, or the (start, stop) columns of a flat grey band in it."""
    background = cv2.GaussianBlur(rng.uniform(0, 255, (SIZE[1], SIZE[0])).astype(np.float32), (0, 0), 1.5)
    if flat is not None:
        background[:, flat[0]:flat[1]] = 128.0
    strip = cv2.GaussianBlur(rng.uniform(0, 255, (SIZE[1], SIZE[0])).astype(np.float32), (0, 0), 1.5)

    def frame(s):
        img = background.copy()
        img[:, x0 + s:x0 + s + 14] = np.roll(strip, s, axis=1)[:, x0 + s:x0 + s + 14]
        return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    return frame(0), frame(shift)


def test_lk_flow_targets_measure_a_thin_strip_moving_over_a_still_background(scene):
    """A 14 px wide textured strip moves 3 px right over a still textured background: the nodes on
    the strip (3 px or more inside its edges) get its motion, the background's nodes none, and the
    nodes on a flat grey band (nothing for a window to lock onto) no target, unless the dense flow
    fills them in ('lk+dense')."""
    _, cam, _, _ = scene
    x0 = 300
    grey = _grey_pair(*_strip_frames(np.random.default_rng(3), x0, 3, flat=(480, 580)))
    ys = np.arange(100, 380, 10.0)
    on_strip = np.c_[np.full_like(ys, x0 + 7.0), ys]
    beside = np.c_[np.full_like(ys, x0 - 40.0), ys]
    flat = np.c_[np.full_like(ys, 530.0), ys]
    pos, labels = _nodes_at(cam, np.r_[on_strip, beside, flat])
    ft = lk_flow_targets(cam, grey, pos, labels, outliers="reject", window_px=7, fb_threshold_px=1.0)
    n = len(ys)
    assert ft.valid[:n].mean() > 0.8 and ft.valid[n:2 * n].mean() > 0.8 and not ft.valid[2 * n:].any()
    motion = ft.target - np.r_[on_strip, beside, flat]
    assert np.median(motion[:n][ft.valid[:n], 0]) == pytest.approx(3.0, abs=0.2)
    assert np.abs(np.median(motion[n:2 * n][ft.valid[n:2 * n]], axis=0)).max() < 0.1
    # 'lk+dense': the nodes Lucas-Kanade measures keep its targets; the others take the dense flow's.
    mixed = lk_flow_targets(cam, grey, pos, labels, outliers="reject", window_px=7, fb_threshold_px=1.0, dense=True)
    dense = flow_targets(cam, grey, pos, labels, outliers="reject")
    np.testing.assert_array_equal(mixed.target[ft.valid], ft.target[ft.valid])
    np.testing.assert_array_equal(mixed.valid, ft.valid | dense.valid)
    filled = ~ft.valid & dense.valid
    assert filled[2 * n:].all()
    np.testing.assert_array_equal(mixed.target[filled], dense.target[filled])


def test_lk_flow_targets_started_at_a_predicted_position_follow_a_fast_thin_strip(scene):
    """The strip moves 20 px: tracked from the previous projection through the pyramid, whose coarse
    levels see mostly the still background, few of its nodes get its motion; started where the
    prediction puts them (3 px short of the truth) at full resolution, nearly all do. Nodes whose
    predicted motion is below guess_min_px (the background's: none) keep the unguided tracks, and
    with guess_fill_only so do the nodes whose unguided track has a target."""
    _, cam, _, _ = scene
    x0, shift = 300, 20
    grey = _grey_pair(*_strip_frames(np.random.default_rng(4), x0, shift))
    ys = np.arange(100, 380, 10.0)
    on_strip = np.c_[np.full_like(ys, x0 + 7.0), ys]
    beside = np.c_[np.full_like(ys, x0 - 40.0), ys]
    uv = np.r_[on_strip, beside]
    pos, labels = _nodes_at(cam, uv)
    n = len(ys)
    guess_uv = uv + np.r_[np.tile([shift - 3.0, 0.0], (n, 1)), np.zeros((n, 2))]
    guess_pos, _ = _nodes_at(cam, guess_uv)
    kw = dict(outliers="reject", window_px=7, fb_threshold_px=1.0)
    plain = lk_flow_targets(cam, grey, pos, labels, **kw)
    guided = lk_flow_targets(cam, grey, pos, labels, guess_positions_cam=guess_pos, guess_min_px=2.0, **kw)

    def right(ft):
        return ft.valid[:n] & (np.abs(ft.target[:n, 0] - uv[:n, 0] - shift) < 0.5) & (np.abs(ft.target[:n, 1] - uv[:n, 1]) < 0.5)
    assert right(plain).mean() < 0.5
    assert right(guided).mean() > 0.8
    np.testing.assert_array_equal(guided.valid[n:], plain.valid[n:])
    np.testing.assert_array_equal(guided.target[n:], plain.target[n:])
    fill = lk_flow_targets(cam, grey, pos, labels, guess_positions_cam=guess_pos, guess_min_px=2.0,
                           guess_fill_only=True, **kw)
    np.testing.assert_array_equal(fill.target[plain.valid], plain.target[plain.valid])
    assert (fill.valid | ~plain.valid).all() and right(fill).sum() > right(plain).sum()


def test_lk_flow_targets_rules_for_a_failed_round_trip(scene):
    """Where the current frame shows something else (a patch replaced), the round trip fails:
    'reject' drops those nodes, 'robust' keeps every converged one, 'weighted' keeps them with the
    round trip's error as extra variance; a node whose target leaves the image never has one."""
    _, cam, _, _ = scene
    rng = np.random.default_rng(5)
    photo, other = (np.repeat(cv2.GaussianBlur(rng.uniform(0, 255, (SIZE[1], SIZE[0])).astype(np.float32), (0, 0),
                                               1.5).astype(np.uint8)[..., None], 3, axis=2) for _ in range(2))
    moved = cv2.warpAffine(photo, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    moved[200:300, 100:540] = other[200:300, 100:540]
    grey = _grey_pair(photo, moved)
    xs, ys = np.meshgrid(np.arange(120.0, 520.0, 20.0), np.arange(60.0, 420.0, 20.0))
    uv = np.c_[xs.ravel(), ys.ravel()]
    uv = np.r_[uv, [[SIZE[0] - 1.5, 240.0]]]          # its target, 2 px right, is off the image
    pos, labels = _nodes_at(cam, uv)
    replaced = (uv[:, 1] > 190) & (uv[:, 1] < 310) & (uv[:, 0] < 550)
    kw = dict(window_px=7, fb_threshold_px=1.0)
    reject = lk_flow_targets(cam, grey, pos, labels, outliers="reject", **kw)
    robust = lk_flow_targets(cam, grey, pos, labels, outliers="robust", **kw)
    weighted = lk_flow_targets(cam, grey, pos, labels, outliers="weighted", **kw)
    clean = ~replaced
    clean[-1] = False
    assert reject.valid[clean].mean() > 0.9
    assert reject.valid[replaced].mean() < 0.5 * reject.valid[clean].mean()
    assert not (reject.valid & ~robust.valid).any() and robust.valid.sum() > reject.valid.sum()
    assert np.array_equal(weighted.valid, robust.valid)
    lost = robust.valid & ~reject.valid
    assert (weighted.extra_var[lost] > 1.0).all()
    assert (weighted.extra_var[reject.valid] <= 1.0).all()
    assert not (reject.valid[-1] or robust.valid[-1] or weighted.valid[-1])


def test_flow_targets_reject_outliers_only_when_asked_and_never_undefined_flow(scene):
    """'reject' drops the nodes whose flow failed the checks; 'robust' keeps them; a NaN flow (an
    oracle's undefined motion) or a target off the image is never a measurement."""
    model, cam, q, feats = scene
    prev = state_at(model, cam, q)
    uv = prev.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    seen = flow_targets(cam, feats, prev.positions, prev.labels, outliers="robust").valid
    px = np.rint(uv[seen]).astype(int)
    # Mark half of the seen nodes' pixels as outliers and make the flow undefined at a few others.
    outlier = np.zeros_like(feats.flow_outlier)
    flagged, undefined = px[::2], px[1::8]
    outlier[flagged[:, 1], flagged[:, 0]] = True
    flow = feats.flow.copy()
    flow[undefined[:, 1], undefined[:, 0]] = np.nan
    marked = replace(feats, flow=flow, flow_outlier=outlier)
    robust = flow_targets(cam, marked, prev.positions, prev.labels, outliers="robust")
    reject = flow_targets(cam, marked, prev.positions, prev.labels, outliers="reject")
    idx = np.nonzero(seen)[0]
    assert not robust.valid[idx[1::8]].any() and not reject.valid[idx[1::8]].any()
    # The flagged nodes whose bilinear sample touches no undefined pixel.
    x0, y0 = np.floor(uv[idx[::2]]).astype(int).T
    clean = np.isfinite(flow[y0, x0]).all(1) & np.isfinite(flow[y0, x0 + 1]).all(1) & \
        np.isfinite(flow[y0 + 1, x0]).all(1) & np.isfinite(flow[y0 + 1, x0 + 1]).all(1)
    kept = idx[::2][clean]
    assert kept.size > 0.3 * idx[::2].size
    assert robust.valid[kept].all() and not reject.valid[kept].any()
    assert np.isfinite(robust.target).all()
    # 'weighted' measures what 'robust' does, each vector's squared scale grown by its own
    # forward-backward error squared; the other rules add nothing.
    error = np.zeros(feats.flow_outlier.shape, np.float32)
    error[flagged[:, 1], flagged[:, 0]] = 3.0
    weighted = flow_targets(cam, replace(marked, flow_fb_error=error), prev.positions, prev.labels, outliers="weighted")
    np.testing.assert_array_equal(weighted.valid, robust.valid)
    np.testing.assert_array_equal(weighted.target, robust.target)
    assert np.all(weighted.extra_var[kept] == 9.0)
    assert np.all(weighted.extra_var[weighted.valid & (weighted.extra_var != 9.0)] == 0.0)
    assert not robust.extra_var.any() and not reject.extra_var.any()
    with pytest.raises(ValueError, match="forward-backward"):
        flow_targets(cam, replace(marked, flow_fb_error=None), prev.positions, prev.labels, outliers="weighted")
    # A flow that carries every node off the image leaves none measured, in either mode.
    off = replace(feats, flow=np.full_like(feats.flow, 10.0 * SIZE[0]))
    assert not flow_targets(cam, off, prev.positions, prev.labels, outliers="robust").valid.any()


def test_photometric_templates_are_the_previous_brightness_at_the_previous_projections(scene):
    """The scene's frame is the photograph shifted by (2, 1) px: a node that showed grey level I at
    u_prev in the previous frame shows it at u_prev + (2, 1) now (the residual vanishes there)."""
    model, cam, q, feats = scene
    prev = state_at(model, cam, q)
    pt = photometric_templates(cam, feats, prev.positions, prev.labels)
    uv = prev.positions @ cam.K.T
    uv = uv[:, :2] / uv[:, 2:3]
    assert pt.valid.sum() > 0.3 * len(uv)
    assert not pt.valid[prev.labels == NodeLabel.BACK_FACING].any()
    inner = pt.valid & np.all((uv > 10) & (uv < np.array(SIZE) - 10), axis=1)
    prev_img, cur_img = feats.prev_intensity.astype(float), feats.intensity.astype(float)
    at = np.rint(uv[inner]).astype(int)
    exact = inner & np.all(np.abs(uv - np.rint(uv)) < 1e-9, axis=1)   # none, in general: check sampled values
    np.testing.assert_allclose(pt.template[exact], prev_img[at[exact[inner], 1], at[exact[inner], 0]])
    shifted = np.array([cur_img[y + 1, x + 2] for x, y in at])
    here = np.array([prev_img[y, x] for x, y in at])
    # At the nearest pixel the template is within a pixel's change of brightness of prev_img, and the
    # shifted current image repeats prev_img there (up to the border reflection and smoothing).
    assert np.median(np.abs(shifted - here)) < 0.5
    assert np.median(np.abs(pt.template[inner] - here)) < np.median(np.abs(np.diff(prev_img, axis=1)))


def test_photometric_term_pulls_the_pose_along_the_image_motion(scene):
    """The frame is the previous one shifted by (2, 1) px: from the previous pose the motion term's
    gradient points towards the pose translated with the image, whose cost is lower; with identical
    frames the previous pose is a stationary point of the motion term."""
    model, cam, q, feats = scene
    photo = cv2.resize(skimage.data.astronaut(), SIZE)
    still = FeatureExtractor(image_size=SIZE).extract(photo, photo)
    slide = np.array([j.kind == "slide" for j in model.spec.joints])
    assert slide.sum() == 3, "body34's root has three slide DOFs (world x, y, z)"
    st = state_at(model, cam, q)
    z = float(np.median(st.positions[:, 2]))
    step = np.zeros(model.ndof)
    step[slide] = cam.R.T @ np.array([2.0 * z / cam.K[0, 0], 1.0 * z / cam.K[1, 1], 0.0])  # camera -> world
    for f, moved in ((feats, True), (still, False)):
        lik = make_likelihood(model, cam, f, q_prev=q, motion="photometric")
        assert isinstance(lik.photometric, PhotometricTemplates) and lik.photometric.valid.sum() > 100
        no_edges = replace(lik.associate(st), n_match=np.zeros(len(st.labels), np.int64))
        f0, g, _ = lik.evaluate(st, no_edges)
        if not moved:
            np.testing.assert_allclose(g, 0.0, atol=1e-12)
            continue
        assert g @ step < 0, "the motion term's descent direction moves the body with the image"
        assert lik.evaluate(state_at(model, cam, q + step, st.labels), no_edges, derivs=False) < f0


def _assert_same_associations(a, b):
    for name in ("n_match", "match_nrm", "fused_uv", "fused_w"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for i in np.flatnonzero(a.n_match):  # the match slots a node filled
        np.testing.assert_array_equal(a.match_uv[i, :a.n_match[i]], b.match_uv[i, :a.n_match[i]])
        np.testing.assert_array_equal(a.match_w[i, :a.n_match[i]], b.match_w[i, :a.n_match[i]])


def test_edge_searches_of_unmoved_bodies_are_reused_exactly(scene):
    """arm8's torso and head never move: their searches, made once per frame, give what a fresh
    search gives at every pose, and a model of other proportions (nodes elsewhere) is searched anew."""
    _, cam, _, feats = scene
    model = BodyModel(skeleton("arm8"))
    lik = make_likelihood(model, cam, feats)
    fresh = ObservationLikelihood(cam, feats, model.tree.ancestor, lik.params)
    rng = np.random.default_rng(3)
    unmoved = ~model.tree.ancestor.any(axis=1)[model.node_body]
    reused = 0
    for _ in range(6):
        st = state_at(model, cam, rng.uniform(model.lower, model.upper))
        got = lik.associate(st)
        # The reference: every contour node searched (a new likelihood per pose has no earlier searches).
        _assert_same_associations(got, ObservationLikelihood(cam, feats, model.tree.ancestor, lik.params)
                                  ._associate(st.positions, st.normals, st.labels, _AssociationMemo.empty(len(got.n_match))))
        contour = st.labels == NodeLabel.CONTOUR
        reused += int((contour & unmoved & (got.n_match > 0)).sum())
    assert reused > 20
    other = model.with_params(replace(model.props, stature=1.05 * model.props.stature))
    st = state_at(other, cam, np.zeros(other.ndof))
    _assert_same_associations(lik.associate(st), fresh.associate(st))
