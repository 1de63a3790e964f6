"""Motion primitives, their composition and physics playback (simbench.generation.motions, simbench.generation.physics)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from simbench.generation.bodies import load_model
from simbench.generation.motions import PRIMITIVES, MotionError, MotionSegment, ParamSpec, synthesize
from simbench.generation.physics import simulate
from simbench.generation.posecheck import INTERPENETRATION_TOL_M, check_trajectory
from simbench.generation.subject import draw_proportions
from tracker.skeleton import Proportions, skeleton

FPS = 30.0
FRAMES = 90  # 3 s
CONTACT_STRIDE = 3
# Smoothness bounds for generated motion (finite differences at 30 fps): brisk human motion,
# but no jumps. Hinges in rad/s and rad/s^2, root translation in m/s and m/s^2.
MAX_HINGE_SPEED, MAX_HINGE_ACCEL = 15.0, 250.0
MAX_SLIDE_SPEED, MAX_SLIDE_ACCEL = 1.0, 30.0
# The floor: the lowest flesh point of a grounded full body stays within this band (m).
FLOOR_BAND = (-0.0005, 0.002)
# Physics playback must stay this close to the script (rad for joints, m for the root position).
PHYS_TOL_RAD, PHYS_TOL_M, PHYS_LIMIT_TOL = 0.05, 0.01, 0.01

CASES = [(p, m) for p in PRIMITIVES for m in PRIMITIVES[p].models]
SUBJECTS = {
    "standard": lambda: Proportions(),
    "loose": lambda: draw_proportions(np.random.default_rng(11), loose_clothing=0.3),
}


def _segment(name: str) -> MotionSegment:
    return MotionSegment(name, 0.2, 2.6)


def _floor_gap(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """Per frame, the smallest signed distance between the floor and any flesh geom (m)."""
    data = mujoco.MjData(model)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    out = []
    for qt in q:
        data.qpos[:] = qt
        mujoco.mj_kinematics(model, data)
        out.append(min(mujoco.mj_geomDistance(model, data, floor, g, 1.0, None)
                       for g in range(model.ngeom) if g != floor))
    return np.array(out)


@pytest.mark.parametrize("subject", sorted(SUBJECTS))
@pytest.mark.parametrize("prim,model_name", CASES)
def test_primitive_is_valid_smooth_and_grounded(prim, model_name, subject):
    spec, props = skeleton(model_name), SUBJECTS[subject]()
    q = synthesize(spec, props, [_segment(prim)], FPS, FRAMES, np.random.default_rng(0))
    assert q.shape == (FRAMES, spec.ndof) and np.all(np.isfinite(q))
    model = load_model(spec, props)
    r = check_trajectory(model, q, FPS, stride=CONTACT_STRIDE)
    assert r.ok(INTERPENETRATION_TOL_M), r
    assert r.max_hinge_speed_rad_s <= MAX_HINGE_SPEED and r.max_hinge_accel_rad_s2 <= MAX_HINGE_ACCEL, r
    assert r.max_slide_speed_m_s <= MAX_SLIDE_SPEED and r.max_slide_accel_m_s2 <= MAX_SLIDE_ACCEL, r
    moving = np.abs(q - q[0]).max()
    assert moving > 0.02, "the primitive must move something"
    if "root_tz" in spec.dof_names:
        gap = _floor_gap(model, q[::CONTACT_STRIDE])
        assert FLOOR_BAND[0] <= gap.min() and gap.max() <= FLOOR_BAND[1], (gap.min(), gap.max())


@pytest.mark.parametrize("prim,model_name", [c for c in CASES if c[1] != "body30"])
def test_seed_reproducible_and_varied(prim, model_name):
    spec, props = skeleton(model_name), Proportions()
    a, b, c = (synthesize(spec, props, [_segment(prim)], FPS, 60, np.random.default_rng(s)) for s in (4, 4, 5))
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_every_parameter_extreme_stays_valid():
    """Each numeric parameter at its lo and hi (others default), each choice, on body34 or arm8."""
    rng = np.random.default_rng(1)
    for name, prim in PRIMITIVES.items():
        model_name = "body34" if "body34" in prim.models else prim.models[0]
        spec, props = skeleton(model_name), Proportions()
        model = load_model(spec, props)
        variants = []
        for key, ps in prim.params.items():
            variants += [{key: v} for v in (ps.choices or (ps.lo, ps.hi))]
        for params in variants:
            q = synthesize(spec, props, [MotionSegment(name, 0.0, 2.0, params)], FPS, 60, rng)
            r = check_trajectory(model, q, FPS, stride=4)
            assert r.ok(), (name, params, r)


def test_overlapping_schedule_blends_smoothly():
    spec = skeleton("body34")
    rng = np.random.default_rng(2)
    props = draw_proportions(rng, loose_clothing=0.1)
    segs = [
        MotionSegment("stand", 0.0, 8.0), MotionSegment("pivot", 0.3, 2.5, {"amplitude": 1.2}),
        MotionSegment("reach", 2.0, 2.0, {"arm": "left"}), MotionSegment("walk_in_place", 3.5, 2.5),
        MotionSegment("turn", 4.0, 1.5, {"turns": 0.5}), MotionSegment("squat", 5.5, 2.0),
        MotionSegment("wave", 6.5, 1.5),
    ]
    q = synthesize(spec, props, segs, FPS, 240, rng, facing_yaw=0.4)
    r = check_trajectory(load_model(spec, props), q, FPS, stride=4)
    assert r.ok(), r
    assert r.max_hinge_speed_rad_s <= MAX_HINGE_SPEED and r.max_hinge_accel_rad_s2 <= MAX_HINGE_ACCEL, r
    assert r.max_slide_speed_m_s <= MAX_SLIDE_SPEED and r.max_slide_accel_m_s2 <= MAX_SLIDE_ACCEL, r
    yaw = q[:, spec.dof_names.index("root_rz")]
    assert yaw[-1] == pytest.approx(0.4 + math.pi, abs=0.1 * math.pi)  # the half turn is kept
    assert np.hypot(q[:, 0], q[:, 1]).max() < 0.25  # stays near its spot


def _wrist_world(spec, props, q, name="r_wrist"):
    model = load_model(spec, props)
    data = mujoco.MjData(model)
    out = []
    for qt in q:
        data.qpos[:] = qt
        mujoco.mj_kinematics(model, data)
        out.append(data.site(name).xpos.copy())
    return np.array(out)


@pytest.mark.parametrize("model_name", ["body34", "arm8"])
@pytest.mark.parametrize("facing", [0.0, math.pi / 2])
def test_reach_moves_the_hand_toward_or_away_from_the_camera(model_name, facing):
    spec, props = skeleton(model_name), Proportions()
    dx = {}
    for direction in ("toward", "away"):
        seg = MotionSegment("reach", 0.0, 3.0, {"direction": direction})
        q = synthesize(spec, props, [seg], FPS, FRAMES, np.random.default_rng(0), facing_yaw=facing)
        w = _wrist_world(spec, props, q)
        dx[direction] = w[FRAMES // 2, 0] - w[0, 0]  # world x: towards the default camera
    assert dx["toward"] > 0.25
    assert dx["away"] < -0.05


def test_pivot_and_squat_do_what_they_say():
    spec, props = skeleton("body34"), Proportions()
    q = synthesize(spec, props, [MotionSegment("pivot", 0.0, 4.0, {"amplitude": 1.0, "rate_hz": 0.5})],
                   FPS, 120, np.random.default_rng(0))
    yaw = q[:, spec.dof_names.index("root_rz")]
    assert 0.75 <= yaw.max() <= 1.1 and -1.1 <= yaw.min() <= -0.75
    q = synthesize(spec, props, [MotionSegment("squat", 0.0, 3.0, {"depth": 1.0})], FPS, FRAMES,
                   np.random.default_rng(0))
    tz = q[:, spec.dof_names.index("root_tz")]
    assert tz[0] - tz.min() > 0.15  # the pelvis drops
    feet = np.stack([_wrist_world(spec, props, q, n) for n in ("l_ankle", "r_ankle")])
    assert np.abs(feet - feet[:, :1]).max() < 0.02  # feet stay planted


@pytest.mark.parametrize("seg, field", [
    (MotionSegment("fly", 0, 1), "name"),
    (MotionSegment("squat", 0, 1), "name"),  # not supported by arm8
    (MotionSegment("wave", 0, 1, {"arm": "left"}), "params.arm"),  # arm8 has a right arm only
    (MotionSegment("wave", 0, 1, {"rate_hz": 9.0}), "params.rate_hz"),
    (MotionSegment("wave", 0, 1, {"colour": 1}), "params.colour"),
    (MotionSegment("wave", -1, 1), "start"),
    (MotionSegment("wave", 0, 0), "duration"),
    (MotionSegment("wave", "soon", 1), "start"),
])
def test_bad_segments_name_the_field(seg, field):
    with pytest.raises(MotionError) as e:
        synthesize(skeleton("arm8"), Proportions(), [seg], FPS, 10, np.random.default_rng(0))
    assert e.value.field == field and e.value.allowed


def test_param_spec_checks_types_and_ranges():
    reps = PRIMITIVES["squat"].params["repetitions"]
    assert reps.check("repetitions", 2.0) == 2 and isinstance(reps.check("repetitions", 2.0), int)
    for bad in (1.5, True, "2", 9):
        with pytest.raises(MotionError, match=r"an integer in \[1, 5\]"):
            reps.check("repetitions", bad)
    with pytest.raises(MotionError, match="one of 'toward', 'away'"):
        PRIMITIVES["reach"].resolve({"direction": "up"})
    assert dict(PRIMITIVES["reach"].resolve({}))["direction"] == "toward"
    with pytest.raises(ValueError):
        ParamSpec(5.0, 0.0, 1.0)


@pytest.mark.parametrize("prim,model_name", [("walk_in_place", "body34"), ("kick", "body30"),
                                             ("arm_bend_rotate", "arm8"), ("pivot", "body34")])
def test_physics_playback_tracks_the_script(prim, model_name):
    spec, props = skeleton(model_name), Proportions()
    q = synthesize(spec, props, [_segment(prim)], FPS, FRAMES, np.random.default_rng(0))
    model = load_model(spec, props)
    qs = simulate(model, q, FPS, kp=900.0, kd=60.0, substeps=16)
    assert qs.shape == q.shape
    slide = np.array([j.kind == "slide" for j in spec.joints])
    err = np.abs(qs - q)
    assert err[:, ~slide].max() < PHYS_TOL_RAD
    if slide.any():
        assert err[:, slide].max() < PHYS_TOL_M
    lo, hi = spec.bounds()
    assert np.all(qs >= lo - PHYS_LIMIT_TOL) and np.all(qs <= hi + PHYS_LIMIT_TOL)
    assert check_trajectory(model, qs, FPS, stride=CONTACT_STRIDE).max_penetration_m <= INTERPENETRATION_TOL_M


def test_physics_enforces_what_the_script_violates():
    # A script that drives the elbow 0.4 rad past its limit and the body 5 cm into the floor:
    # the simulation keeps the joint at its limit and the feet on the floor.
    spec, props = skeleton("body34"), Proportions()
    q = synthesize(spec, props, [MotionSegment("stand", 0.0, 1.0)], FPS, 30, np.random.default_rng(0))
    elbow = spec.dof_names.index("r_elbow")
    hi = spec.joints[elbow].range[1]
    q[:, elbow] = np.linspace(q[0, elbow], hi + 0.4, 30)
    q[:, spec.dof_names.index("root_tz")] -= np.linspace(0.0, 0.05, 30)
    model = load_model(spec, props)
    qs = simulate(model, q, FPS)
    assert qs[:, elbow].max() < hi + 0.05
    assert _floor_gap(model, qs[-5:]).min() > -0.02
