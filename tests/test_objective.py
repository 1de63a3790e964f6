"""The frame objective: protocol, configuration, its terms, and a local fit on a synthetic frame."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at
from tracker.errors import InputError
from tracker.features import FeatureConfig, FeatureExtractor
from tracker.irls import fit_frame
from tracker.likelihood import lk_flow_targets, part_flow_targets, with_aperture
from tracker.objective import FrameObjective, ObjectiveConfig, measure_motion
from tracker.optimizer import minimize
import tracker.point_tracks as pt
from tracker.skeleton import skeleton

SIZE = (640, 480)


def paint(model, cam, q, background):
    """A synthetic frame: every part's projected node hull, far parts first (painter's algorithm)."""
    pose = model.forward(q)
    pw, _ = model.nodes_world(pose)
    depth, uv = cam.world_to_cam(pw)[:, 2], cam.project(pw)
    img = background.copy()
    parts = np.unique(model.node_body)
    for b in sorted(parts, key=lambda b: -depth[model.node_body == b].mean()):
        hull = cv2.convexHull(np.round(uv[model.node_body == b] * 4).astype(np.int32))
        colour = tuple(int(c) for c in ((70 + 37 * b) % 200 + 40, (200 - 23 * b) % 180 + 40, (90 + 51 * b) % 190 + 40))
        cv2.fillConvexPoly(img, hull, colour, lineType=cv2.LINE_AA, shift=2)
    return img


@pytest.fixture(scope="module")
def arm():
    model = BodyModel(skeleton("arm8"), nodes_total=500)
    K = intrinsics_from_fovy(np.deg2rad(40), SIZE)
    cam = Camera(K, look_at(np.array([2.2, -0.8, 1.3]), np.array([0.0, -0.3, 1.25])), SIZE)
    q = np.clip([0.1, 0.1, 0.6, 0.4, 0.2, 0.8, 0.2, 0.1], model.lower, model.upper)
    frame = paint(model, cam, q, np.full((SIZE[1], SIZE[0], 3), 110, np.uint8))
    return model, cam, q, frame


def _textured_pair(frame, seed, shift):
    """`frame` with uniform noise of +-40 grey levels (from default_rng(seed)), blurred by 1 px, and
    that image moved by shift (dx, dy) px; and the generator, for further draws."""
    rng = np.random.default_rng(seed)
    textured = np.clip(frame.astype(int) + rng.integers(-40, 40, frame.shape[:2])[..., None], 0, 255).astype(np.uint8)
    textured = cv2.GaussianBlur(textured, (0, 0), 1.0)
    moved = cv2.warpAffine(textured, np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]), SIZE,
                           borderMode=cv2.BORDER_REFLECT)
    return textured, moved, rng


def keypoint_error_mm(model, x, q):
    return 1000 * np.linalg.norm(model.keypoints(model.forward(x)) - model.keypoints(model.forward(q)), axis=1).mean()


def test_protocol_bounds_and_eval_count(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    obj = FrameObjective(model, cam, feats, None, ObjectiveConfig())
    assert obj.dim == model.ndof
    np.testing.assert_array_equal(obj.lower, model.lower)
    np.testing.assert_array_equal(obj.upper, model.upper)
    free = FrameObjective(model, cam, feats, None, ObjectiveConfig(use_limits=False))
    assert np.all(np.isneginf(free.lower)) and np.all(np.isposinf(free.upper))
    f = obj.cost(q)
    f2, g, H = obj.cost_grad_hess(q)
    assert obj.n_evals == 2 and f == pytest.approx(f2, rel=1e-12)
    assert g.shape == (obj.dim,) and H.shape == (obj.dim, obj.dim)
    with pytest.raises(ValueError):
        obj.cost(np.zeros(obj.dim + 1))


def test_cost_is_the_sum_of_its_terms(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    x = q.copy()
    x[5] = 2.4  # a strongly bent elbow brings the hand close to the upper arm and torso
    full = FrameObjective(model, cam, feats, None, ObjectiveConfig(stabiliser_weight=0.3))
    bare = FrameObjective(model, cam, feats, None,
                          ObjectiveConfig(use_interpenetration=False, use_stabiliser=False))
    parts = full.likelihood.cost(full._state(x)[0])
    assert bare.cost(x) == pytest.approx(parts, rel=1e-12)
    prior = sum(p.cost(x) for p in full.priors) + full.interpenetration.cost(x)
    assert prior > 0
    assert full.cost(x) == pytest.approx(parts + prior, rel=1e-12)
    fb, gb, Hb = bare.cost_grad_hess(x)
    ff, gf, Hf = full.cost_grad_hess(x)
    gp = sum(p.evaluate(x)[1] for p in full.priors) + full.interpenetration.evaluate(x)[1]
    np.testing.assert_allclose(gf, gb + gp, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("kwargs,field", [
    (dict(potential="huber"), "potential"),
    (dict(k_occ=-0.5), "k_occ"),
    (dict(k_motion=1.5), "k_motion"),
    (dict(sigma=0.0), "sigma"),
])
def test_bad_config_is_input_error(kwargs, field):
    with pytest.raises(InputError, match=field):
        ObjectiveConfig(**kwargs)


def test_flow_term_anchors_to_the_previous_pose(arm):
    """Identical consecutive frames: zero flow, so eq. 9's targets (the dense flow's) are the previous
    projections and the flow term is minimal, with zero gradient, at the previous pose."""
    model, cam, q, frame = arm
    textured = frame.copy()
    rng = np.random.default_rng(0)
    noise = rng.integers(-40, 40, frame.shape[:2])
    textured = np.clip(textured.astype(int) + noise[..., None], 0, 255).astype(np.uint8)
    feats = FeatureExtractor(image_size=SIZE).extract(textured, textured)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source="dense")
    with_flow = FrameObjective(model, cam, feats, q, cfg)
    assert with_flow.likelihood.flow is not None and with_flow.likelihood.flow.valid.sum() > 50
    no_flow = FrameObjective(model, cam, feats, q, replace(cfg, use_flow=False))
    assert no_flow.likelihood.flow is None and no_flow.likelihood.photometric is None
    st = with_flow._state(q)[0]
    assoc = with_flow.likelihood.associate(st)
    _, g_with, _ = with_flow.likelihood.evaluate(st, assoc)
    _, g_without, _ = no_flow.likelihood.evaluate(st, assoc)
    np.testing.assert_allclose(g_with, g_without, atol=1e-12)   # flow residuals vanish at x_prev
    x = q + 0.03
    assert with_flow.cost(x) - no_flow.cost(x) > with_flow.cost(q) - no_flow.cost(q) + 1e-3


def test_part_matching_supplies_the_flow_targets_when_asked(arm):
    """flow_source = 'parts': the flow term's targets are the parts' matched motions from the previous
    pose (here two identical textured frames: every matched part stays put), and the grey images are
    required."""
    model, cam, q, frame = arm
    rng = np.random.default_rng(1)
    textured = np.clip(frame.astype(int) + rng.integers(-40, 40, frame.shape[:2])[..., None], 0, 255).astype(np.uint8)
    feats = FeatureExtractor(FeatureConfig(grey=True), SIZE).extract(textured, textured)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source="parts")
    obj = FrameObjective(model, cam, feats, q, cfg)
    st = obj._state(q)[0]
    direct = part_flow_targets(cam, feats, st.positions, st.labels, model.node_body)
    np.testing.assert_array_equal(obj.likelihood.flow.valid, direct.valid)
    np.testing.assert_array_equal(obj.likelihood.flow.target, direct.target)
    assert direct.valid.sum() > 50
    uv = cam.project(model.nodes_world(model.forward(q))[0])
    # Within the parabola's sub-pixel bias (the score is not quadratic between its one-pixel samples).
    assert np.median(np.linalg.norm(direct.target[direct.valid] - uv[direct.valid], axis=1)) < 0.25
    with pytest.raises(ValueError, match="grey"):
        FrameObjective(model, cam, FeatureExtractor(image_size=SIZE).extract(textured, textured), q, cfg)


def test_lucas_kanade_supplies_the_flow_targets_when_asked(arm):
    """flow_source = 'lk': the flow term's targets are lk_flow_targets' from the previous pose under
    the config's outlier rule, window and threshold (here a textured frame moved by (1.5, -1) px)."""
    model, cam, q, frame = arm
    textured, moved, _ = _textured_pair(frame, 2, (1.5, -1.0))
    feats = FeatureExtractor(FeatureConfig(point_tracks=True), SIZE).extract(textured, moved)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source="lk", lk_window_px=9,
                          flow_outliers="weighted")
    obj = FrameObjective(model, cam, feats, q, cfg)
    st = obj._state(q)[0]
    direct = lk_flow_targets(cam, feats, st.positions, st.labels, outliers="weighted", window_px=9,
                             fb_threshold_px=cfg.lk_fb_threshold_px)
    np.testing.assert_array_equal(obj.likelihood.flow.valid, direct.valid)
    np.testing.assert_array_equal(obj.likelihood.flow.target, direct.target)
    np.testing.assert_array_equal(obj.likelihood.flow.extra_var, direct.extra_var)
    assert direct.valid.sum() > 50
    uv = cam.project(model.nodes_world(model.forward(q))[0])
    assert np.median(np.linalg.norm(direct.target[direct.valid] - uv[direct.valid] - [1.5, -1.0], axis=1)) < 0.2
    with pytest.raises(ValueError, match="point_tracks"):
        FrameObjective(model, cam, FeatureExtractor(FeatureConfig(point_tracks=False), SIZE).extract(textured, moved), q,
                       cfg)


def test_flow_residuals_are_weighted_by_their_window_s_aperture_when_asked(arm):
    """flow_aperture_noise > 0: the flow term's targets (here 'lk+dense''s) carry with_aperture's
    weights at the previous pose's nodes, with the residual's scale flow_sigma at this frame's
    width (flow_sigma is given at 1280 px wide: 1 px there is 0.5 px in these 640 px frames);
    the default 0 leaves eq. 9's isotropic residual (no weights)."""
    model, cam, q, frame = arm
    textured, moved, _ = _textured_pair(frame, 5, (1.5, -1.0))
    feats = FeatureExtractor(FeatureConfig(point_tracks=True), SIZE).extract(textured, moved)
    plain = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_aperture_noise=0.0,
                            flow_sigma=1.0, reference_width_px=1280)
    assert FrameObjective(model, cam, feats, q, plain).likelihood.flow.whiten is None
    cfg = replace(plain, flow_aperture_noise=12.0)
    obj = FrameObjective(model, cam, feats, q, cfg)
    st = obj._state(q)[0]
    expected = with_aperture(FrameObjective(model, cam, feats, q, plain).likelihood.flow, cam, feats, st.positions,
                             st.labels, window_px=cfg.lk_window_px, noise=12.0, sigma_px=0.5)
    np.testing.assert_array_equal(obj.likelihood.flow.whiten, expected.whiten)
    np.testing.assert_array_equal(obj.likelihood.flow.target, expected.target)
    assert not np.allclose(expected.whiten[expected.valid], [1.0, 0.0, 1.0])


@pytest.mark.parametrize("source", ["lk+dense", "parts+lk", "dense"])
def test_measuring_a_frame_s_anchors_at_once_changes_no_objective(arm, source, monkeypatch):
    """measure_motion tracks the nodes seen at several previous poses in one Lucas-Kanade run (forward
    and back: two OpenCV calls); the FrameObjectives then built on those poses find every track made,
    and their targets are those of objectives built on the same frame pair without it. A flow source
    without Lucas-Kanade measures nothing ahead."""
    model, cam, q, frame = arm
    textured, moved, _ = _textured_pair(frame, 4, (2.0, 1.0))
    extract = lambda: FeatureExtractor(FeatureConfig(grey=True, point_tracks=True), SIZE).extract(textured, moved)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source=source)
    anchors = np.stack([q, np.clip(q + 0.08, model.lower, model.upper), np.clip(q - 0.1, model.lower, model.upper)])
    alone = [FrameObjective(model, cam, extract(), a, cfg).likelihood.flow for a in anchors]
    calls = []
    real = pt.cv2.calcOpticalFlowPyrLK
    monkeypatch.setattr(pt.cv2, "calcOpticalFlowPyrLK", lambda *a, **kw: calls.append(len(a[2])) or real(*a, **kw))
    feats = extract()
    measure_motion(model, cam, feats, anchors, cfg)
    assert len(calls) == (0 if source == "dense" else 2)
    prepared = [FrameObjective(model, cam, feats, a, cfg).likelihood.flow for a in anchors]
    assert len(calls) == (0 if source == "dense" else 2)       # every objective's tracks were made ahead
    for a, b in zip(alone, prepared):
        assert a.valid.sum() > 50
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.target, b.target)
        np.testing.assert_array_equal(a.extra_var, b.extra_var)


@pytest.mark.parametrize("rule", ["none", "velocity", "velocity-fill"])
def test_lucas_kanade_starts_at_the_predicted_pose_only_when_asked(arm, rule):
    """x_pred: the pose the tracker predicts. With lk_guess 'none' it is ignored; otherwise the flow
    term's targets are lk_flow_targets' with that pose's nodes as the guess, guess_min_px scaled to
    the frame's width (given at 1280 px wide here: 4 px there is 2 in these 640 px frames)."""
    model, cam, q, frame = arm
    textured, moved, _ = _textured_pair(frame, 3, (4.0, 0.0))
    feats = FeatureExtractor(FeatureConfig(point_tracks=True), SIZE).extract(textured, moved)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source="lk", lk_guess=rule,
                          lk_guess_min_px=4.0, reference_width_px=1280)
    x_pred = np.clip(q + 0.05, model.lower, model.upper)
    obj = FrameObjective(model, cam, feats, q, cfg, x_pred=x_pred)
    st, pred = obj._state(q)[0], obj._state(x_pred)[0]
    kw = dict(outliers=cfg.flow_outliers, window_px=cfg.lk_window_px, fb_threshold_px=cfg.lk_fb_threshold_px)
    plain = lk_flow_targets(cam, feats, st.positions, st.labels, **kw)
    expected = plain if rule == "none" else lk_flow_targets(
        cam, feats, st.positions, st.labels, guess_positions_cam=pred.positions,
        guess_min_px=2.0,
        guess_fill_only=rule == "velocity-fill", **kw)
    np.testing.assert_array_equal(obj.likelihood.flow.valid, expected.valid)
    np.testing.assert_array_equal(obj.likelihood.flow.target, expected.target)
    if rule == "velocity":
        assert not np.array_equal(expected.target, plain.target)


def test_part_matching_beside_lucas_kanade_keeps_its_targets_on_every_unmatched_part(arm):
    """flow_source = 'parts+lk': each part's nodes take either its match (where the match explains
    its pixels better) or, all of them, 'lk+dense''s targets; nodes 'lk+dense' measures keep a target.
    Here a textured frame moved by (1.5, -1) px: Lucas-Kanade explains every part as well as its
    match, so its targets stay; with fresh noise on the moved frame its windows err and the parts'
    rigid matches replace them."""
    model, cam, q, frame = arm
    textured, moved, rng = _textured_pair(frame, 3, (1.5, -1.0))
    noisy = np.clip(moved.astype(int) + rng.integers(-60, 60, frame.shape[:2])[..., None], 0, 255).astype(np.uint8)
    cfg = ObjectiveConfig(use_interpenetration=False, use_stabiliser=False, flow_source="parts+lk")
    uv = cam.project(model.nodes_world(model.forward(q))[0])
    shares = []
    for cur in (moved, noisy):
        feats = FeatureExtractor(FeatureConfig(grey=True, point_tracks=True), SIZE).extract(textured, cur)
        both = FrameObjective(model, cam, feats, q, cfg).likelihood.flow
        lk = FrameObjective(model, cam, feats, q, replace(cfg, flow_source="lk+dense")).likelihood.flow
        assert both.valid[lk.valid].all()
        from_lk = both.valid & lk.valid & (both.target == lk.target).all(axis=1)
        for b in np.unique(model.node_body[both.valid & lk.valid]):
            on = both.valid & lk.valid & (model.node_body == b)
            assert from_lk[on].all() or not from_lk[on].any(), f"part {b} mixes its match with Lucas-Kanade's"
        assert np.median(np.linalg.norm(both.target[both.valid] - uv[both.valid] - [1.5, -1.0], axis=1)) < 0.3
        shares.append(from_lk[both.valid].mean())
    assert shares[0] == 1.0 and shares[1] < 0.9, shares
    no_tracks = FeatureExtractor(FeatureConfig(grey=True, point_tracks=False), SIZE).extract(textured, moved)
    with pytest.raises(ValueError, match="point_tracks"):
        FrameObjective(model, cam, no_tracks, q, cfg)


def test_the_true_pose_is_a_minimum_along_every_dof(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    obj = FrameObjective(model, cam, feats, None, ObjectiveConfig(use_stabiliser=False, use_interpenetration=False))
    f_true = obj.cost(q)
    # The wrist DOFs swing the small hand ellipsoid (a few dozen nodes): too weak a cue for a
    # strict minimum at 0.08 rad among the label switches of its contour nodes. Without flow (a
    # first frame) interior nodes cost nu whatever the pose, so the upper arm's axial rotation is
    # seen only through the forearm's contour: a rise of a few 1e-4 (about 1/N per node).
    for d in [i for i, n in enumerate(model.dof_names) if "wrist" not in n]:
        for step in (0.08, -0.08):
            assert obj.cost(q + step * np.eye(model.ndof)[d]) > f_true + 2e-4, (model.dof_names[d], step)


def test_local_optimisation_lowers_the_cost(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    obj = FrameObjective(model, cam, feats, None, ObjectiveConfig())
    x0 = q + np.array([0.0, 0.0, 0.05, -0.05, 0.0, 0.06, 0.0, 0.0])
    res = minimize(obj, x0, max_iter=60)
    assert res.cost < obj.cost(x0) - 1e-3
    assert np.all(res.x >= obj.lower) and np.all(res.x <= obj.upper)


def test_pixel_scales_follow_the_image_width():
    cfg = ObjectiveConfig(sigma=4.0, search_window_px=15)
    half = cfg.observation_params(320)
    assert half.potential.sigma == pytest.approx(2.0) and half.window_px == 8
    full = cfg.observation_params(640)
    assert full.potential.sigma == pytest.approx(4.0) and full.window_px == 15
    fixed = ObjectiveConfig(reference_width_px=0).observation_params(320)
    assert fixed.potential.sigma == pytest.approx(4.0) and fixed.window_px == 15


def test_frozen_view_equals_the_full_cost_at_its_anchor_and_is_smooth(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    obj = FrameObjective(model, cam, feats, None, ObjectiveConfig())
    x = q + 0.02
    frozen = obj.freeze(x)
    f, g, H = obj.cost_grad_hess(x)
    ff, gf, Hf = frozen.cost_grad_hess(x)
    assert ff == pytest.approx(f, rel=1e-12)
    np.testing.assert_allclose(gf, g, rtol=1e-10, atol=1e-14)
    # Labels and assignments held: the gradient is that of a smooth function, even where the
    # full cost re-labels nodes between the finite-difference points.
    h = 1e-6
    fd = np.array([(frozen.cost(x + h * e) - frozen.cost(x - h * e)) / (2 * h) for e in np.eye(obj.dim)])
    np.testing.assert_allclose(gf, fd, rtol=1e-4, atol=1e-6 * np.abs(gf).max())


def test_irls_fit_descends_within_its_budget(arm):
    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    obj = FrameObjective(model, cam, feats, None, ObjectiveConfig())
    x0 = q + np.array([0.0, 0.0, 0.05, -0.05, 0.0, 0.06, 0.0, 0.0])
    res = fit_frame(obj, x0)
    assert res.cost < obj.cost(x0) - 1e-3
    assert res.cost == pytest.approx(obj.cost(res.x), rel=1e-12)   # the full cost at the end point
    assert np.all(res.x >= obj.lower) and np.all(res.x <= obj.upper)
    assert res.covariance.shape == (obj.dim, obj.dim)
    n0 = obj.n_evals
    capped = fit_frame(obj, x0, max_cost_evals=6)
    assert capped.cost_evals <= 6 and obj.n_evals - n0 == capped.cost_evals


def test_shared_interpenetration_term_gives_the_same_objective(arm):
    from tracker.objective import interpenetration_term

    model, cam, q, frame = arm
    feats = FeatureExtractor(image_size=SIZE).extract(None, frame)
    config = ObjectiveConfig()
    x = q.copy()
    x[5] = 2.4  # the bent elbow makes the interpenetration term non-zero
    term = interpenetration_term(model, config)
    shared = FrameObjective(model, cam, feats, None, config, interpenetration=term)
    own = FrameObjective(model, cam, feats, None, config)
    assert shared.interpenetration is term and own.interpenetration is not term
    assert shared.interpenetration.cost(x) > 0
    f_s, g_s, H_s = shared.cost_grad_hess(x)
    f_o, g_o, H_o = own.cost_grad_hess(x)
    assert f_s == f_o and np.array_equal(g_s, g_o) and np.array_equal(H_s, H_o)
    with pytest.raises(ValueError):
        FrameObjective(model, cam, feats, None, replace(config, interpenetration_weight=2 * config.interpenetration_weight),
                       interpenetration=term)


def test_frozen_evaluations_equal_fresh_ones_exactly(arm):
    """A frozen view visits arm8's unmoved leading nodes (torso, head) once and resumes from their
    cost afterwards; every later evaluation equals a fresh view's full pass to the bit."""
    model, cam, q, frame = arm
    moved = cv2.warpAffine(frame, np.float32([[1, 0, 1.5], [0, 1, -1.0]]), SIZE, borderMode=cv2.BORDER_REFLECT)
    feats = FeatureExtractor(image_size=SIZE).extract(frame, moved)
    obj = FrameObjective(model, cam, feats, q, ObjectiveConfig())
    frozen = obj.freeze(q)
    rng = np.random.default_rng(11)
    for k in range(5):
        x = np.clip(q + rng.normal(0.0, 0.05, q.size), model.lower, model.upper)
        fresh = obj.freeze(q)
        if k % 2:
            assert frozen.cost(x) == fresh.cost(x)
        else:
            for a, b in zip(frozen.cost_grad_hess(x), fresh.cost_grad_hess(x)):
                np.testing.assert_array_equal(a, b)
    prefix = frozen.unmoved_prefix
    assert prefix is not None and prefix[0] == np.count_nonzero(~model.tree.ancestor.any(axis=1)[model.node_body])
    assert prefix[0] > 0 and prefix[1] > 0
