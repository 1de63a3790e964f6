"""Forward kinematics and Jacobians of tracker.kinematics / BodyModel against MuJoCo's own."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from simbench.generation.bodies import load_model
from tracker.body_model import BodyModel
from tracker.kinematics import PROPORTION_NAMES, point_jacobian
from tracker.skeleton import SEGMENT_GROUPS, Proportions, skeleton

SKELETON_NAMES = ("body34", "body30", "arm8")


def random_props(rng: np.random.Generator, spec) -> Proportions:
    # Two decimals: simbench writes MJCF numbers with 9 significant digits, so these products of
    # short decimals reach MuJoCo exactly and the comparison can be held to 1e-9.
    def draw(lo, hi, size=None):
        return np.round(rng.uniform(lo, hi, size), 2)

    return Proportions(
        stature=float(draw(1.5, 1.95)),
        lengths={g: float(draw(0.85, 1.15)) for g in SEGMENT_GROUPS},
        flesh={b.name: tuple(float(v) for v in draw(0.8, 1.2, 3)) for b in spec.bodies},
    )


def random_q(rng: np.random.Generator, spec) -> np.ndarray:
    lo, hi = spec.bounds()
    root_slide = np.array([j.kind == "slide" for j in spec.joints])
    lo = np.where(np.isfinite(lo), lo, np.where(root_slide, -1.5, -np.pi))
    hi = np.where(np.isfinite(hi), hi, np.where(root_slide, 1.5, np.pi))
    return rng.uniform(lo, hi)


def cases():
    rng = np.random.default_rng(20030501)
    for name in SKELETON_NAMES:
        spec = skeleton(name)
        yield pytest.param(name, Proportions(), id=f"{name}-standard")
        yield pytest.param(name, random_props(rng, spec), id=f"{name}-random")


@pytest.mark.parametrize("name,props", list(cases()))
def test_fk_and_jacobians_match_mujoco(name, props):
    spec = skeleton(name)
    model = BodyModel(spec, props)
    mj = load_model(spec, props, floor=False)
    data = mujoco.MjData(mj)
    assert mj.nq == mj.nv == model.ndof
    body_ids = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, n) for n in model.body_names]
    site_ids = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, n) for n in model.joint_names]
    rng = np.random.default_rng([SKELETON_NAMES.index(name), int(props.stature * 100)])
    jacp, jacr = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
    for _ in range(3):
        q = random_q(rng, spec)
        data.qpos[:] = q
        mujoco.mj_forward(mj, data)
        pose = model.forward(q)
        np.testing.assert_allclose(pose.rotations.reshape(-1, 9), data.xmat[body_ids], atol=1e-9)
        np.testing.assert_allclose(pose.origins, data.xpos[body_ids], atol=1e-9)
        np.testing.assert_allclose(pose.axes, data.xaxis, atol=1e-9)
        np.testing.assert_allclose(pose.anchors, data.xanchor, atol=1e-9)
        np.testing.assert_allclose(model.keypoints(pose), data.site_xpos[site_ids], atol=1e-9)

        jac = model.keypoint_jacobian(q)
        for j, sid in enumerate(site_ids):
            mujoco.mj_jacSite(mj, data, jacp, jacr, sid)
            np.testing.assert_allclose(jac[j], jacp, atol=1e-9)

        # Points fixed in bodies (a sample of surface nodes) against mj_jac.
        pick = rng.choice(model.nnodes, size=12, replace=False)
        nodes = model.nodes_world(pose)[0][pick]
        jn = point_jacobian(pose, model.node_body[pick], nodes)
        for k, n in enumerate(pick):
            mujoco.mj_jac(mj, data, jacp, jacr, nodes[k], body_ids[model.node_body[n]])
            np.testing.assert_allclose(jn[k], jacp, atol=1e-9)


def test_nodes_ride_on_mujoco_flesh_ellipsoids():
    spec = skeleton("body34")
    props = random_props(np.random.default_rng(7), spec)
    model = BodyModel(spec, props)
    mj = load_model(spec, props, floor=False)
    data = mujoco.MjData(mj)
    q = random_q(np.random.default_rng(8), spec)
    data.qpos[:] = q
    mujoco.mj_forward(mj, data)
    pos, _ = model.nodes_world(model.forward(q))
    for b, name in enumerate(model.body_names):
        g = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_flesh")
        local = (pos[model.node_body == b] - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
        np.testing.assert_allclose(np.sum((local / mj.geom_size[g]) ** 2, axis=1), 1.0, atol=1e-9)


@pytest.mark.parametrize("name", SKELETON_NAMES)
def test_proportion_jacobians_match_finite_differences(name):
    spec = skeleton(name)
    rng = np.random.default_rng(11)
    props = random_props(rng, spec)
    model = BodyModel(spec, props)
    q = random_q(rng, spec)
    pose = model.forward(q)
    jk = model.keypoint_proportion_jacobian(pose)
    jn = model.node_proportion_jacobian(pose)
    assert jk.shape == (len(model.joint_names), 3, len(PROPORTION_NAMES))
    x_i = model.tree.proportion_vector()
    h = 1e-6

    def evaluate(x):
        m = model.with_params(Proportions(float(x[0]), dict(zip(SEGMENT_GROUPS, x[1:])), props.flesh), model.shape)
        p = m.forward(q)
        return m.keypoints(p), m.nodes_world(p)[0]

    for c in range(len(x_i)):
        e = np.zeros_like(x_i)
        e[c] = h
        (kp, nodes_p), (km, nodes_m) = evaluate(x_i + e), evaluate(x_i - e)
        np.testing.assert_allclose(jk[:, :, c], (kp - km) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(jn[:, :, c], (nodes_p - nodes_m) / (2 * h), atol=1e-7)
    # Not vacuous: every group that owns a bone moves some keypoint.
    assert np.count_nonzero(np.abs(jk).max(axis=(0, 1)) > 1e-3) >= 3
