"""Body models (simbench.generation.bodies), subjects (simbench.generation.subject) and the pose checks (simbench.generation.posecheck)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from simbench.generation.bodies import load_model
from simbench.generation.motions import neutral_pose
from simbench.generation.posecheck import (
    INTERPENETRATION_TOL_M, PoseProblem, check_trajectory, max_self_penetration,
)
from simbench.generation.subject import MAX_DEVIATION, draw_proportions
from tracker.skeleton import SEGMENT_GROUPS, SKELETONS, Proportions, skeleton

EXPECTED_DOF = {"body34": 34, "body30": 30, "arm8": 8}


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_model_loads_with_expected_dofs(name):
    spec = skeleton(name)
    model = load_model(spec)
    assert model.nq == model.nv == spec.ndof == EXPECTED_DOF[name]
    assert tuple(model.joint(i).name for i in range(model.njnt)) == spec.dof_names
    for k in spec.joint_names:  # every keypoint is a site
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, k) >= 0


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_joint_limits(name):
    spec = skeleton(name)
    model = load_model(spec)
    for i, j in enumerate(spec.joints):
        if j.name.startswith("root_"):
            assert j.range is None and not model.jnt_limited[i], j.name
        else:
            assert model.jnt_limited[i], j.name
            lo, hi = model.jnt_range[i]
            assert lo < hi and np.allclose((lo, hi), j.range), j.name


@pytest.mark.parametrize("name", sorted(EXPECTED_DOF))
def test_rest_pose_has_no_interpenetration(name):
    model = load_model(name)
    depth, pair = max_self_penetration(model, mujoco.MjData(model), np.zeros(model.nq))
    assert depth == 0.0, pair


@pytest.mark.parametrize("name", ["body34", "arm8"])
def test_neutral_pose_clears_loose_clothing(name):
    # At qpos = 0 the forearms of a loosely clothed subject sink ~7 cm into the hips; the neutral
    # pose must abduct the arms enough to clear them.
    spec = skeleton(name)
    props = draw_proportions(np.random.default_rng(3), loose_clothing=0.3)
    model = load_model(spec, props)
    q = neutral_pose(spec, props)
    depth, pair = max_self_penetration(model, mujoco.MjData(model), np.array([q[n] for n in spec.dof_names]))
    assert depth == 0.0, pair
    lo, hi = spec.bounds()
    qv = np.array([q[n] for n in spec.dof_names])
    assert np.all(qv >= lo) and np.all(qv <= hi)


def test_draw_proportions_deterministic_symmetric_and_bounded():
    a = draw_proportions(np.random.default_rng(7))
    b = draw_proportions(np.random.default_rng(7))
    c = draw_proportions(np.random.default_rng(8))
    assert a == b
    assert a.stature != c.stature and dict(a.lengths) != dict(c.lengths)
    assert 1.60 <= a.stature <= 1.90
    assert set(a.lengths) == set(SEGMENT_GROUPS)
    for s in list(a.lengths.values()) + [x for v in a.flesh.values() for x in v]:
        assert 1 - MAX_DEVIATION - 1e-12 <= s <= 1 + MAX_DEVIATION + 1e-12
    bodies = {b.name for spec in SKELETONS.values() for b in spec.bodies}
    assert set(a.flesh) == bodies
    for n in bodies:
        if n.startswith("l_"):
            assert a.flesh[n] == a.flesh["r_" + n[2:]]


def test_draw_proportions_extremes_are_clipped():
    p = draw_proportions(np.random.default_rng(0), length_variation=0.10, flesh_variation=0.10,
                         stature_range=(1.575, 1.925))
    scales = np.array(list(p.lengths.values()))
    assert np.all(np.abs(scales - 1) <= MAX_DEVIATION + 1e-12) and np.ptp(scales) > 0.05


def test_loose_clothing_inflates_girth_only():
    tight = draw_proportions(np.random.default_rng(5))
    loose = draw_proportions(np.random.default_rng(5), loose_clothing=0.2)
    assert tight.stature == loose.stature and dict(tight.lengths) == dict(loose.lengths)
    for body in ("torso", "l_upper_arm", "r_thigh"):
        t, l_ = np.array(tight.flesh[body]), np.array(loose.flesh[body])
        assert np.allclose(l_[:2], 1.2 * t[:2]) and l_[2] == t[2]
    assert loose.flesh["head"] == tight.flesh["head"]


@pytest.mark.parametrize("kwargs, word", [
    ({"stature_range": (1.2, 1.8)}, "stature_range"),
    ({"stature_range": (1.8, 1.7)}, "stature_range"),
    ({"length_variation": 0.2}, "length_variation"),
    ({"flesh_variation": -0.01}, "flesh_variation"),
    ({"loose_clothing": 0.5}, "loose_clothing"),
])
def test_draw_proportions_rejects_bad_arguments(kwargs, word):
    with pytest.raises(ValueError, match=rf"{word}.*must be in \["):
        draw_proportions(np.random.default_rng(0), **kwargs)


def test_posecheck_finds_interpenetration_and_limit_violations():
    spec = skeleton("body34")
    model = load_model(spec, Proportions())
    q = np.zeros((3, spec.ndof))
    q[:, spec.dof_names.index("root_tz")] = 0.93
    # frame 1: left arm pressed inwards (adducted), forearm and hand through the hip
    q[1, spec.dof_names.index("l_shoulder_abd")] = -0.35
    # frame 2: knee bent beyond its range
    knee = spec.dof_names.index("r_knee")
    q[2, knee] = spec.joints[knee].range[1] + 0.1
    r = check_trajectory(model, q, fps=30.0)
    assert r.max_penetration_m > INTERPENETRATION_TOL_M and r.worst_frame == 1
    assert any("l_" in g for g in r.worst_pair)
    assert r.worst_limit_dof == "r_knee" and r.max_limit_violation == pytest.approx(0.1)
    assert set(r.problems()) == {PoseProblem.JOINT_LIMIT, PoseProblem.INTERPENETRATION} and not r.ok()
    clean = check_trajectory(model, q[:1], fps=30.0)
    assert clean.ok() and clean.max_hinge_speed_rad_s == 0.0


def test_posecheck_speeds():
    spec = skeleton("arm8")
    model = load_model(spec)
    q = np.zeros((10, spec.ndof))
    elbow = spec.dof_names.index("r_elbow")
    q[:, elbow] = 0.1 + 0.05 * np.arange(10) ** 2  # accel 0.1 rad/frame^2
    r = check_trajectory(model, q, fps=10.0, stride=4)
    assert r.max_hinge_speed_rad_s == pytest.approx(0.05 * 17 * 10)
    assert r.max_hinge_accel_rad_s2 == pytest.approx(0.1 * 100)
    assert r.frames_checked == 4 and r.max_slide_speed_m_s == 0.0
