"""The one-call frozen evaluation (tracker.evaluator): the same bits as the kernels called one by
one, and derivatives that finite differences confirm, with every term live (edges, flow and
brightness, stabiliser, interpenetration)."""

import cv2
import numpy as np
import pytest

from tracker.body_model import BodyModel
from tracker.camera import Camera, intrinsics_from_fovy, look_at
from tracker.evaluator import place_pose, state_buffers
from tracker.features import FeatureExtractor
from tracker.objective import FrameObjective, ObjectiveConfig, _model_frames
from tracker.skeleton import skeleton

SIZE = (320, 240)
# arm8 with the hand pushed into the torso: the interpenetration term is far from zero.
HAND_IN_TORSO = np.array([0.37, 0.15, 2.1, 1.28, 0.51, 2.45, -0.14, 0.26])


def _frame(model, cam, q, rng):
    """A textured synthetic frame: each node a disc in its part's colour, with per-node shading,
    over a noisy background (edges at the part outlines, texture for the flow and brightness)."""
    img = rng.integers(60, 90, (SIZE[1], SIZE[0], 3)).astype(np.uint8)
    pw, _ = model.nodes_world(model.forward(q))
    uv, depth = cam.project(pw), cam.world_to_cam(pw)[:, 2]
    for n in np.argsort(-depth):
        b = model.node_body[n]
        shade = 0.7 + 0.3 * ((n * 7919) % 13) / 12
        colour = tuple(int(shade * c) for c in ((70 + 37 * b) % 200 + 40, (200 - 23 * b) % 180 + 40, 120))
        cv2.circle(img, (int(round(uv[n, 0])), int(round(uv[n, 1]))), 3, colour, -1)
    return img


def _objective(name, q, config, seed):
    rng = np.random.default_rng(seed)
    model = BodyModel(skeleton(name), nodes_total=500)
    K = intrinsics_from_fovy(np.deg2rad(40), SIZE)
    target = model.forward(q).origins.mean(axis=0)
    cam = Camera(K, look_at(target + np.array([3.0, -1.2, 0.3]), target), SIZE)
    q_prev = np.clip(q - 0.02, model.lower, model.upper)
    feats = FeatureExtractor(image_size=SIZE).extract(_frame(model, cam, q_prev, rng), _frame(model, cam, q, rng))
    return model, FrameObjective(model, cam, feats, q_prev, config), q


def _poses(model, q, rng, n):
    lim = np.isfinite(model.lower)
    out = []
    for _ in range(n):
        x = q.copy()
        x[lim] = np.clip(q[lim] + rng.normal(0.0, 0.03, lim.sum()), model.lower[lim], model.upper[lim])
        out.append(x)
    return out


@pytest.fixture(scope="module")
def arm():
    config = ObjectiveConfig(motion_term="flow+photometric")
    return _objective("arm8", HAND_IN_TORSO, config, 0)


@pytest.fixture(scope="module")
def body():
    model = BodyModel(skeleton("body34"), nodes_total=500)
    q = np.zeros(model.ndof)
    q[2] = 0.93
    for d in ("l_shoulder_abd", "r_shoulder_abd"):
        if d in model.dof_names:
            q[model.dof_names.index(d)] = -0.1  # arms against the hips: interpenetration is live
    return _objective("body34", np.clip(q, model.lower, model.upper), ObjectiveConfig(), 1)


@pytest.mark.parametrize("which", ["arm", "body"])
def test_frozen_evaluation_is_the_kernels_called_one_by_one(which, request):
    model, obj, q = request.getfixturevalue(which)
    rng = np.random.default_rng(5)
    frozen = obj.freeze(_poses(model, q, rng, 1)[0])
    stabiliser, = obj.priors
    assert obj.likelihood.flow.valid.sum() > 20
    for k, x in enumerate(_poses(model, frozen.x_anchor, rng, 4)):
        state, parts = state_buffers(model, frozen.labels)
        place_pose(model, obj.camera, x, state, parts)
        frames = _model_frames(state, parts)
        f_obs, g, H = obj.likelihood.evaluate(state, frozen.assoc)
        f = f_obs + stabiliser.add_to(x, g, H)
        inter = obj.interpenetration.add_frames_to(*frames, g, H)
        assert inter > 0.0
        f = f + inter
        if k % 2:
            assert frozen.cost(x) == f_obs + (stabiliser.cost(x) + obj.interpenetration.cost_frames(*frames))
        ff, gf, Hf = frozen.cost_grad_hess(x)
        assert ff == f
        np.testing.assert_array_equal(gf, g)
        np.testing.assert_array_equal(Hf, H)


@pytest.mark.parametrize("which", ["arm", "body"])
def test_frozen_gradient_matches_finite_differences(which, request):
    model, obj, q = request.getfixturevalue(which)
    rng = np.random.default_rng(9)
    frozen = obj.freeze(_poses(model, q, rng, 1)[0])
    y = _poses(model, frozen.x_anchor, rng, 1)[0]
    f, g, H = frozen.cost_grad_hess(y)
    h = 1e-6
    fd = np.array([(frozen.cost(y + h * e) - frozen.cost(y - h * e)) / (2 * h) for e in np.eye(obj.dim)])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(g).max())
    assert np.allclose(H, H.T) and np.all(np.linalg.eigvalsh(H) > -1e-9 * np.abs(H).max())
