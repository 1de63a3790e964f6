"""Three-stage initialization: synthetic clicks from a known pose, the contour term's derivatives,
and (slow, needs GL) initialization from generated ci-arm / ci-body sequences."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at
from tracker.features import FeatureExtractor
from tracker.initialization import (InitConfig, StageStatus, _depth_guess, _FitObjective, _stage_bounds,
                                   _volumetric_index, initialize)
from tracker.optimizer import Status
from tracker.sequence_input import InitClicks, load_sequence_input
from tracker.skeleton import SKELETONS, Proportions

CAMERA = Camera(intrinsics_from_fovy(np.deg2rad(45), (640, 480)),
                look_at(np.array([4.0, -0.5, 1.2]), np.array([0.0, 0.0, 0.9])), (640, 480))


def _body_pose(spec, heading: float) -> np.ndarray:
    q = np.zeros(spec.ndof)
    n = spec.dof_names
    for name, v in [("root_tx", 0.2), ("root_tz", 0.98), ("root_rz", heading), ("l_shoulder_abd", 0.6),
                    ("r_shoulder_flex", 0.8), ("r_elbow", 1.0), ("l_hip_flex", 0.5), ("l_knee", 0.7),
                    ("spine_flex", 0.1)]:
        q[n.index(name)] = v
    return q


def _clicks(model: BodyModel, q: np.ndarray, noise_px: float, rng) -> InitClicks:
    uv = CAMERA.project(model.keypoints(model.forward(q)))
    return InitClicks(model.spec.name, model.joint_names, uv + rng.normal(0.0, noise_px, uv.shape), noise_px)


def _heading_error(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


@pytest.mark.parametrize("heading", [0.4, 0.4 + np.pi])  # facing the camera, facing away
def test_body_init_from_synthetic_clicks(heading):
    spec = SKELETONS["body34"]
    truth = BodyModel(spec, Proportions(1.80, {"thigh": 1.05, "upper_arm": 0.96}))
    q_true = _body_pose(spec, heading)
    clicks = _clicks(truth, q_true, 1.0, np.random.default_rng(3))
    res = initialize(BodyModel(spec), CAMERA, clicks, None, rng=np.random.default_rng(1))
    assert res.stages[0].outcome is StageStatus.RAN and len(res.stages[0].start_costs) == InitConfig().starts
    assert [s.outcome for s in res.stages[1:]] == [StageStatus.SKIPPED] * 2
    assert np.sqrt(np.mean(res.reprojection_px ** 2)) < 3.0 and res.reprojection_px.max() < 5.0
    # The left/right labels of the clicks decide between facing toward and away from the camera.
    assert _heading_error(res.q[spec.dof_names.index("root_rz")], heading) < 0.4
    assert np.all(res.q >= res.model.lower) and np.all(res.q <= res.model.upper)
    x = res.model.tree.proportion_vector()
    assert np.all(np.abs(x / np.r_[1.75, np.ones(x.size - 1)] - 1) <= 0.1 + 1e-9)
    # Covariance: symmetric, positive semi-definite, a real (positive) depth uncertainty.
    np.testing.assert_allclose(res.covariance, res.covariance.T, atol=1e-12)
    eig = np.linalg.eigvalsh(res.covariance)
    assert eig.min() > -1e-9 * eig.max() and np.all(np.isfinite(eig))
    assert res.depth_sd_m is not None and res.depth_sd_m > 0.01


def test_depth_guess_is_not_pulled_toward_the_camera_by_click_noise():
    # 2 px noise on bones a few tens of pixels long (320x240): the plain minimum over bones would
    # land ~10% too close; the guess must stay within a few per cent of the true pelvis depth.
    spec = SKELETONS["body34"]
    model = BodyModel(spec)
    camera = Camera(intrinsics_from_fovy(np.deg2rad(50), (320, 240)),
                    look_at(np.array([3.0, -0.4, 1.2]), np.array([0.0, 0.0, 0.9])), (320, 240))
    q = _body_pose(spec, 0.4)
    joints = model.keypoints(model.forward(q))
    true_depth = camera.world_to_cam(joints)[model.joint_names.index("pelvis"), 2]
    uv = camera.project(joints)
    rng = np.random.default_rng(5)
    guesses = np.array([_depth_guess(model, camera, uv + rng.normal(0, 2.0, uv.shape), 2.0) for _ in range(40)])
    assert abs(np.median(guesses) / true_depth - 1) < 0.03
    assert _depth_guess(model, camera, uv, 2.0) >= true_depth * 0.97  # noise-free: an upper-side bound


def test_initial_hypotheses_are_a_weighted_mixture_of_distinct_interpretations():
    spec = SKELETONS["body34"]
    model = BodyModel(spec)
    q_true = _body_pose(spec, 0.4)
    # With the stance prior (on by default) this floating, one-legged pose keeps a single
    # interpretation; the mixture's mechanics need near-ties, so the prior is off here.
    res = initialize(model, CAMERA, _clicks(model, q_true, 2.0, np.random.default_rng(6)), None,
                     rng=np.random.default_rng(1), config=InitConfig(stance_prior=False))
    hyps = res.hypotheses
    assert 2 <= len(hyps) <= InitConfig().max_hypotheses
    np.testing.assert_array_equal(hyps[0].q, res.q)
    np.testing.assert_array_equal(hyps[0].covariance, res.covariance)
    w = np.array([h.weight for h in hyps])
    c = np.array([h.cost for h in hyps])
    assert w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w / w[0], np.exp(-(c - c[0])), rtol=1e-9)  # weights from the costs
    view = res.model
    joints = [CAMERA.world_to_cam(view.keypoints(view.forward(h.q))) for h in hyps]
    for i in range(len(hyps)):
        np.testing.assert_allclose(hyps[i].covariance, hyps[i].covariance.T, atol=1e-12)
        assert np.all(hyps[i].q >= view.lower - 1e-12) and np.all(hyps[i].q <= view.upper + 1e-12)
        for j in range(i):
            assert np.max(np.linalg.norm(joints[i] - joints[j], axis=1)) > InitConfig().hypothesis_tol_m
    # Near-ties: every alternative explains the clicks within the stated gap of the best.
    assert c.max() - c.min() < InitConfig().hypothesis_cost_gap + 5.0


def test_arm_init_from_synthetic_clicks():
    spec = SKELETONS["arm8"]
    model = BodyModel(spec)
    q_true = np.array([0.1, 0.1, 0.5, 0.9, 0.3, 1.2, 0.2, 0.1])
    camera = Camera(intrinsics_from_fovy(np.deg2rad(45), (320, 240)),
                    look_at(np.array([1.9, -0.45, 1.35]), np.array([0.0, -0.3, 1.15])), (320, 240))
    uv = camera.project(model.keypoints(model.forward(q_true)))
    clicks = InitClicks("arm8", model.joint_names, uv + np.random.default_rng(4).normal(0, 1.0, uv.shape), 1.0)
    res = initialize(model, camera, clicks, None, rng=np.random.default_rng(2))
    assert np.sqrt(np.mean(res.reprojection_px ** 2)) < 3.0 and res.reprojection_px.max() < 5.0
    assert res.depth_sd_m is None and res.covariance.shape == (8, 8)


def test_an_unobserved_humeral_twist_stays_at_rest_instead_of_absorbing_the_click_noise():
    """An arm hanging nearly straight (elbow 0.15 rad, as ci-arm starts): the clicks barely see the
    upper arm's twist, so with 2 px click noise the fit without the rest prior turns it to a joint
    limit (the extra freedom fits the noise); with the default prior it stays within 0.2 rad of the
    true 0, and the clicks are still reproduced."""
    spec = SKELETONS["arm8"]
    model = BodyModel(spec)
    names = list(model.dof_names)
    camera = Camera(intrinsics_from_fovy(np.deg2rad(45), (320, 240)),
                    look_at(np.array([1.9, -0.45, 1.35]), np.array([0.0, -0.3, 1.15])), (320, 240))
    q_true = np.zeros(spec.ndof)
    q_true[names.index("r_elbow")], q_true[names.index("r_shoulder_abd")] = 0.15, 0.3
    twist = names.index("r_shoulder_rot")
    lo, hi = spec.joints[twist].range
    uv = camera.project(model.keypoints(model.forward(q_true)))
    for seed in range(4):
        clicks = InitClicks("arm8", model.joint_names, uv + np.random.default_rng(seed).normal(0, 2.0, uv.shape), 2.0)
        free = initialize(model, camera, clicks, None, rng=np.random.default_rng(seed), config=InitConfig(rest_sd_rad=0.0))
        held = initialize(model, camera, clicks, None, rng=np.random.default_rng(seed))
        assert min(free.q[twist] - lo, hi - free.q[twist]) < 0.05
        assert abs(held.q[twist]) < 0.2 and held.reprojection_px.max() < 8.0


def test_mismatched_clicks_raise():
    model = BodyModel(SKELETONS["arm8"])
    clicks = InitClicks("arm8", tuple(reversed(model.joint_names)), np.zeros((len(model.joint_names), 2)))
    with pytest.raises(ValueError, match="clicks name joints"):
        initialize(model, CAMERA, clicks, None, rng=np.random.default_rng(0))


def _silhouette_image(model: BodyModel, q: np.ndarray, camera: Camera) -> np.ndarray:
    """A dark body blob (every projected node as a disc) on a light background: edges at the contour."""
    w, h = camera.image_size
    img = np.full((h, w, 3), 200, np.uint8)
    for u, v in camera.project(model.nodes_world(model.forward(q))[0]):
        cv2.circle(img, (int(round(u)), int(round(v))), 4, (40, 40, 40), -1)
    return img


def _arm_contour_objective():
    """An arm's fit objective on its silhouette image, started off its pose and shape: (obj, z, model, shape)."""
    spec = SKELETONS["arm8"]
    model = BodyModel(spec)
    camera = Camera(intrinsics_from_fovy(np.deg2rad(45), (320, 240)),
                    look_at(np.array([1.9, -0.45, 1.35]), np.array([0.0, -0.3, 1.15])), (320, 240))
    q = np.array([0.1, 0.1, 0.5, 0.9, 0.3, 1.2, 0.2, 0.1])
    features = FeatureExtractor().extract(None, _silhouette_image(model, q, camera))
    clicks = camera.project(model.keypoints(model.forward(q)))
    config = dataclasses.replace(InitConfig(), interpenetration_weight=0.0)
    z_std = np.concatenate([np.zeros(model.ndof), model.param_vector()])
    z = z_std.copy()
    z[:model.ndof] = q + 0.02
    shape = _volumetric_index(model)
    z[shape] *= 1.05
    lo, hi = _stage_bounds(model, z, z_std, config, True, True, shape)
    return _FitObjective(model, camera, clicks, config, lo, hi, z_std, z, shape, features), z, model, shape


def test_contour_term_gradient_and_hessian_with_associations_held_fixed():
    obj, z, model, shape = _arm_contour_objective()
    frozen = obj._contour.associate
    cache = {}

    def fixed(state):  # hold the edge matches of the linearisation point
        if "a" not in cache:
            cache["a"] = frozen(state)
        return cache["a"]

    obj._contour.associate = fixed
    f, g, H = obj._contour_term(z, True)
    assert f > 0 and np.abs(g).max() > 0
    check = np.r_[np.arange(model.ndof), shape[:6]]
    eps = 1e-6
    for i in check:
        e = np.zeros(z.size)
        e[i] = eps
        fd = (obj._contour_term(z + e, False)[0] - obj._contour_term(z - e, False)[0]) / (2 * eps)
        assert fd == pytest.approx(g[i], rel=1e-4, abs=1e-6 * np.abs(g).max())
    assert np.linalg.eigvalsh(H[np.ix_(check, check)]).min() > -1e-9 * np.abs(H).max()


def test_contour_term_sees_a_nodes_matches_only_through_their_fusion():
    """As the tracker's likelihood: one residual per node, to its fused match. A second, farther
    edge on a search line (the limb's far side, texture) moves the term only through the fused
    target and weight, not as a pull of its own towards the middle of the two."""
    obj, z, _, _ = _arm_contour_objective()
    real = obj._contour.associate
    seen = {}

    def with_far_edges(state):
        a = real(state)
        matched = a.n_match > 0
        assert matched.sum() > 10
        uv, w = a.match_uv.copy(), a.match_w.copy()
        rows = np.flatnonzero(matched)
        uv[rows, 1] = a.fused_uv[rows] - 6.0 * a.match_nrm[rows]  # a strong edge 6 px inwards
        w[rows, 1] = 1.0
        uv[rows, 0], w[rows, 0] = a.fused_uv[rows], a.fused_w[rows]
        n = np.where(matched, 2 if seen.get("far") else 1, 0)
        return dataclasses.replace(a, n_match=n, match_uv=uv, match_w=w)

    obj._contour.associate = with_far_edges
    one = obj._contour_term(z, True)
    seen["far"] = True
    two = obj._contour_term(z, True)
    assert two[0] == pytest.approx(one[0], rel=1e-12)
    np.testing.assert_allclose(two[1], one[1], rtol=1e-12, atol=1e-12 * np.abs(one[1]).max())
    np.testing.assert_allclose(two[2], one[2], rtol=1e-12, atol=1e-12 * np.abs(one[2]).max())


def _generated(tmp_path_factory, scene: str):
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene

    spec = load_scene(scene)
    spec = dataclasses.replace(spec, sequence=dataclasses.replace(spec.sequence, duration_s=0.08))
    return generate(spec, tmp_path_factory.mktemp(scene) / "seq", seed=0, progress=False)


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.parametrize("scene", ["ci-arm", "ci-body"])
def test_init_from_generated_sequence(tmp_path_factory, scene):
    seq = load_sequence_input(_generated(tmp_path_factory, scene))
    model = BodyModel(SKELETONS[seq.body_model])
    res = initialize(model, seq.camera, seq.init, seq.frame(0), rng=np.random.default_rng(0))
    assert [s.outcome for s in res.stages] == [StageStatus.RAN] * 3
    assert all(s.status is not Status.NOT_FINITE for s in res.stages)
    # Reprojection error of the recovered 3D joints against the clicks (2 px click noise).
    assert np.sqrt(np.mean(res.reprojection_px ** 2)) < 3.0
    # Stages 2-3 keep the volumetric parameters inside their box around the standard shape.
    x, x_std = res.model.param_vector(), model.param_vector()
    a = [i for i, n in enumerate(model.param_names) if n.endswith((".a1", ".a2"))]
    assert np.all(np.abs(x[a] / x_std[a] - 1) <= 0.25 + 1e-9)


def _upright_clicks_320(noise_px: float, draws: int):
    """ci-body's geometry (320x240, 45 deg, ~3 m): the standard body30 standing at rest, noisy clicks."""
    cam = Camera(intrinsics_from_fovy(np.deg2rad(45), (320, 240)),
                 look_at(np.array([2.9, -0.5, 1.15]), np.array([0.0, 0.0, 0.9])), (320, 240))
    spec = SKELETONS["body30"]
    model = BodyModel(spec)
    q = np.zeros(spec.ndof)
    q[spec.dof_names.index("root_tz")] = 0.94
    kp = model.keypoints(model.forward(q))
    uv = cam.project(kp)
    z_true = cam.world_to_cam(kp)[model.joint_names.index("pelvis"), 2]
    clicks = [InitClicks(spec.name, model.joint_names, uv + np.random.default_rng(s).normal(0.0, noise_px, uv.shape),
                         noise_px) for s in range(draws)]
    return model, cam, clicks, z_true


def _root_depth_errors(config: InitConfig, draws: int = 3) -> np.ndarray:
    model, cam, clicks, z_true = _upright_clicks_320(2.0, draws)
    k = model.joint_names.index("pelvis")
    out = []
    for c in clicks:
        res = initialize(model, cam, c, None, rng=np.random.default_rng(0), config=config)
        out.append(cam.world_to_cam(res.model.keypoints(res.model.forward(res.q)))[k, 2] - z_true)
    return np.array(out)


def test_click_noise_does_not_pull_the_root_toward_the_camera():
    # The subject is the standard body (the stature prior is right), so the depth is observable up to
    # the click noise. The plain MAP over (depth, bone tilts) tilts every bone out of the image plane
    # to absorb the noise in its length and lands the root 14-26 cm too close (measured: -199 mm mean
    # over 4 draws); the bone-tilt Occam factor (BoneTiltTerm) removes that bias (-20 mm mean).
    # The stance prior pins this standing body's depth by itself, so it is off to test the factor alone;
    # the rest prior holds the limb angles (and so the tilts) back a little, so the plain MAP has none.
    errs = _root_depth_errors(InitConfig(stance_prior=False))
    assert abs(errs.mean()) < 0.06 and np.all(np.abs(errs) < 0.08), errs
    plain = _root_depth_errors(InitConfig(bone_tilt_weight=0.0, stance_prior=False, rest_sd_rad=0.0), draws=1)
    assert plain[0] < -0.1, plain   # the mechanism the term corrects


def _checked_keypoint_term(term, model: BodyModel, q: np.ndarray, rtol: float, atol: float) -> float:
    """A keypoint term's cost at q, after checking its gradient against central differences over q
    and its Hessian for positive semi-definiteness."""
    pose = model.forward(q)
    f, g, H = term.cost_grad_hess(model.keypoints(pose), model.keypoint_jacobian(pose))
    assert np.all(np.linalg.eigvalsh(H) > -1e-9)

    def cost(x):
        return term.cost(model.keypoints(model.forward(x)))

    eps = 1e-6
    num = np.array([(cost(q + eps * e) - cost(q - eps * e)) / (2 * eps) for e in np.eye(model.ndof)])
    np.testing.assert_allclose(g, num, rtol=rtol, atol=atol)
    assert f == pytest.approx(cost(q), rel=1e-12)
    return f


def test_bone_tilt_term_gradient_and_hessian():
    from tracker.initialization import BoneTiltTerm
    model, cam, clicks, _ = _upright_clicks_320(2.0, 1)
    term = BoneTiltTerm.for_model(model, cam, clicks[0].joints_2d, 2.0 * np.sqrt(2.0), 1.0)
    rng = np.random.default_rng(0)
    q = np.zeros(model.ndof)
    q[model.dof_names.index("root_tz")] = 0.94
    q[[i for i, n in enumerate(model.dof_names) if not n.startswith("root_")]] += rng.normal(0.0, 0.3, model.ndof - 6)
    f = _checked_keypoint_term(term, model, q, rtol=1e-4, atol=1e-6)
    assert f > 0
    pose = model.forward(q)
    # Far from in-plane, the Lorentzian's IRLS Hessian is the Gauss-Newton part: J^T diag(1/(s^2+e^2)) J.
    e, *_ = term._extent(model.keypoints(pose))
    assert np.isfinite(e).all() and e.size == len(model.spec.limbs)


def _standing(model: BodyModel) -> np.ndarray:
    """model at rest with its soles on the floor (z = 0), facing +x (the camera of _upright_clicks_320)."""
    q = np.zeros(model.ndof)
    k = model.joint_names.index("l_toe")
    q[model.dof_names.index("root_tz")] = -model.keypoints(model.forward(q))[k, 2]
    return q


def test_stance_term_gradient_hessian_and_zero_at_a_standing_body():
    from tracker.initialization import StanceTerm
    model, _, clicks, _ = _upright_clicks_320(2.0, 1)
    term = StanceTerm.for_model(model, clicks[0].joints_2d, InitConfig())
    q0 = _standing(model)
    assert term.cost(model.keypoints(model.forward(q0))) == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(2)
    q = q0 + rng.normal(0.0, 0.15, model.ndof)      # feet off the floor, pelvis off the ankles
    assert _checked_keypoint_term(term, model, q, rtol=1e-5, atol=1e-7) > 1.0
    # Without feet, without the clicks of one, or switched off: no term.
    no_toe = clicks[0].joints_2d.copy()
    no_toe[model.joint_names.index("r_toe")] = np.nan
    assert StanceTerm.for_model(model, no_toe, InitConfig()) is None
    assert StanceTerm.for_model(model, clicks[0].joints_2d, InitConfig(stance_prior=False)) is None
    arm = BodyModel(SKELETONS["arm8"])
    assert StanceTerm.for_model(arm, np.zeros((len(arm.joint_names), 2)), InitConfig()) is None


def test_stance_prior_resolves_the_scale_of_a_tall_subject():
    # Clicks fix a body only up to scale against distance, so a subject 7 % taller than the standard
    # body lands where the stature prior puts it: ~7 % of 3 m too close. Its feet on the floor and
    # the known camera height fix the depth.
    cam = _upright_clicks_320(2.0, 1)[1]
    spec = SKELETONS["body30"]
    tall = BodyModel(spec, Proportions(1.88, {}))
    q = _standing(tall)
    kp = tall.keypoints(tall.forward(q))
    k = tall.joint_names.index("pelvis")
    z_true = cam.world_to_cam(kp)[k, 2]
    uv = cam.project(kp) + np.random.default_rng(5).normal(0.0, 1.0, (len(kp), 2))
    clicks = InitClicks(spec.name, tall.joint_names, uv, 1.0)

    def depth_error(config):
        res = initialize(BodyModel(spec), cam, clicks, None, rng=np.random.default_rng(0), config=config)
        return cam.world_to_cam(res.model.keypoints(res.model.forward(res.q)))[k, 2] - z_true

    assert abs(depth_error(InitConfig())) < 0.05
    assert depth_error(InitConfig(stance_prior=False)) < -0.1   # the ambiguity the prior resolves
