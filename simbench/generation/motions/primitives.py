"""The motion primitives: parametrised joint-angle patterns that stress monocular tracking.

Each function returns DOF offsets from the neutral pose (rad; root slides are left to the
compositor's grounding) at local times `tau`. Left and right joints have mirrored axes in
tracker.skeleton, so the same angle values on `l_` and `r_` DOFs give mirror-image poses: the
formulas are written once per side. Signs (body frame, subject facing +x, left = +y):
shoulder_abd > 0 raises the arm sideways, shoulder_flex > 0 forwards, shoulder_rot > 0 rotates it
externally, elbow/knee > 0 flex, hip_flex > 0 lifts the thigh forwards, ankle > 0 points the toe,
spine_flex/neck_flex > 0 bend forwards, root_ry > 0 leans the pelvis forwards, clav_prot > 0 brings
the shoulder forwards. Each segment draws small amplitude / rate / phase variations from its own
generator, so seeds differ while parameters mean the same thing.

Amplitudes are chosen so that every parameter value in range keeps the joints inside their limits
and the flesh apart (tests/test_motions.py checks both).
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping

import numpy as np

from simbench.generation.motions.bvh_source import BVH_PRIMITIVE
from simbench.generation.motions.envelope import minimum_jerk, smooth_pulse
from simbench.generation.motions.params import MotionContext, ParamSpec, Primitive

AMPLITUDE_VARIATION = 0.10
RATE_VARIATION = 0.08
FULL_BODIES = ("body34", "body30")
ALL_MODELS = ("body34", "body30", "arm8")
# Reachable upper-arm azimuths for the left arm in the horizontal body plane (0 = forwards,
# +pi/2 = out to the left): a little across the chest to well behind the shoulder.
_LEFT_ARM_AZIMUTH = (-0.5, 2.3)
_SIDES = ("left", "right")

Offsets = dict[str, np.ndarray]


def _jitter(rng: np.random.Generator, frac: float) -> float:
    return float(1.0 + rng.uniform(-frac, frac))


def _prefix(side: str) -> str:
    return "l_" if side == "left" else "r_"


def _add(out: Offsets, name: str, value: np.ndarray) -> None:
    out[name] = out.get(name, 0.0) + value


def _level_legs(out: Offsets, pitch: np.ndarray, roll: np.ndarray) -> None:
    """Counter-rotate the hips so a pelvis tilt (root_ry, root_rx offsets) keeps the legs vertical."""
    for p, sign in (("l_", 1.0), ("r_", -1.0)):
        _add(out, p + "hip_flex", pitch)
        _add(out, p + "hip_abd", -sign * roll)


def _reach_angles(phi: float, elevation: float, abd_range, flex_range) -> tuple[float, float]:
    """Left-arm (abduction, flexion) pointing the upper arm along azimuth `phi`, `elevation` (rad).

    The upper arm direction after abd a then flex f is (sin f, cos f sin a, -cos f cos a); of the
    solutions of that equation, the one inside the joint ranges (least excess otherwise) is taken.
    """
    d = np.array([math.cos(elevation) * math.cos(phi), math.cos(elevation) * math.sin(phi), math.sin(elevation)])
    f = math.asin(float(np.clip(d[0], -1.0, 1.0)))
    a = math.atan2(d[1], -d[2])

    def excess(ang, rng_):
        return max(0.0, rng_[0] - ang, ang - rng_[1])

    cands = [(a, f), (a - math.pi, math.pi - f), (a + math.pi, math.pi - f)]
    return min(cands, key=lambda c: (excess(c[0], abd_range) + excess(c[1], flex_range), abs(c[0]) + abs(c[1])))


def _clip_angle(x: float, lo: float, hi: float) -> float:
    """`x` (rad) if it lies in [lo, hi] modulo 2 pi, else the bound nearest to it around the circle."""
    x = lo + (x - lo) % (2 * math.pi)
    if x <= hi:
        return x
    return hi if x - hi <= lo + 2 * math.pi - x else lo


def _joint_range(ctx: MotionContext, name: str, margin: float = 0.05) -> tuple[float, float]:
    for j in ctx.spec.joints:
        if j.name == name:
            return j.range[0] + margin, j.range[1] - margin
    raise KeyError(name)


# --- primitives ------------------------------------------------------------------------------

def stand(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Idle standing: small independent sways of the pelvis, spine, head and arms."""
    base = {
        "root_ry": 0.012, "root_rx": 0.010, "spine_flex": 0.02, "spine_lat": 0.015, "spine_twist": 0.03,
        "neck_flex": 0.05, "neck_lat": 0.03, "neck_twist": 0.08,
    }
    for s in "lr":
        base.update({f"{s}_shoulder_flex": 0.04, f"{s}_shoulder_abd": 0.02, f"{s}_elbow": 0.05,
                     f"{s}_clav_elev": 0.02, f"{s}_wrist_flex": 0.05})
    out: Offsets = {}
    for name, amp in base.items():  # fixed order: the draws do not depend on the model
        freq = p["rate_hz"] * rng.uniform(0.7, 1.3)
        phase = rng.uniform(0.0, 2 * math.pi)
        out[name] = p["amplitude"] * amp * np.sin(2 * math.pi * freq * tau + phase)
    for s in "lr":  # the arms sway outwards only, never into the hips
        out[f"{s}_shoulder_abd"] = out[f"{s}_shoulder_abd"] + p["amplitude"] * base[f"{s}_shoulder_abd"]
    _level_legs(out, out["root_ry"], out["root_rx"])
    return out


def pivot(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Turn back and forth in place about the vertical axis; the torso and head lead the pelvis."""
    amp = p["amplitude"] * _jitter(rng, AMPLITUDE_VARIATION)
    w = 2 * math.pi * p["rate_hz"] * _jitter(rng, RATE_VARIATION)
    yaw = amp * np.sin(w * tau)
    return {
        "root_rz": yaw,
        "spine_twist": 0.3 * amp * np.sin(w * tau + 0.5),
        "neck_twist": 0.3 * amp * np.sin(w * tau + 0.9),
        "l_shoulder_abd": 0.08 * amp * np.abs(np.sin(w * tau)) ** 2,
        "r_shoulder_abd": 0.08 * amp * np.abs(np.sin(w * tau)) ** 2,
    }


def turn(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """A net turn in place by `turns` revolutions (minimum-jerk in time), kept after the segment."""
    angle = 2 * math.pi * p["turns"] * _jitter(rng, AMPLITUDE_VARIATION / 2)
    d = ctx.duration_s
    lead = 0.15  # s: the head looks where the body is going
    yaw = angle * minimum_jerk(tau / d)
    head = np.clip(angle * minimum_jerk((tau + lead) / d) - yaw, -0.8, 0.8)
    return {"root_rz": yaw, "neck_twist": head, "spine_twist": 0.5 * head}


def reach(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Reach out with one arm towards (or away from) the camera, hold, come back.

    'toward' is world +x (where the default camera sits), 'away' is world -x; with `facing_yaw`
    the subject is turned, so the direction is taken in its body frame and clipped to what the
    shoulder can reach.
    """
    pre, sgn = _prefix(p["arm"]), (1.0 if p["arm"] == "left" else -1.0)
    world = 0.0 if p["direction"] == "toward" else math.pi
    body = math.remainder(world - ctx.facing_yaw, 2 * math.pi)
    phi = _clip_angle(sgn * body, *_LEFT_ARM_AZIMUTH)  # in the left-arm (mirrored) frame
    elev = p["elevation"] + rng.uniform(-0.05, 0.05)
    abd, flex = _reach_angles(phi, elev, _joint_range(ctx, pre + "shoulder_abd"), _joint_range(ctx, pre + "shoulder_flex"))
    elbow = 0.05 + (1.0 - p["extension"]) * 1.5
    ones = np.ones_like(tau)
    forward = math.cos(phi)
    return {
        pre + "shoulder_abd": (abd - ctx.neutral[pre + "shoulder_abd"]) * ones,
        pre + "shoulder_flex": (flex - ctx.neutral[pre + "shoulder_flex"]) * ones,
        pre + "shoulder_rot": np.zeros_like(tau),  # cross-fades away any rotation in progress
        pre + "elbow": (elbow - ctx.neutral[pre + "elbow"]) * ones,
        pre + "clav_prot": 0.25 * forward * ones,
        pre + "clav_elev": 0.1 * ones,
        "spine_twist": -sgn * 0.25 * forward * ones,
        "spine_flex": 0.12 * max(forward, 0.0) * ones,
    }


def arm_bend_rotate(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """The paper's arm sequence: elbow bending, upper-arm rotation and the shoulder swinging in depth."""
    pre, sgn = _prefix(p["arm"]), (1.0 if p["arm"] == "left" else -1.0)
    w = 2 * math.pi * p["rate_hz"] * _jitter(rng, RATE_VARIATION)
    k = _jitter(rng, AMPLITUDE_VARIATION)
    ph = rng.uniform(0.0, 2 * math.pi, 2)
    depth = p["depth_amplitude"] * k * np.sin(w * tau)
    ones = np.ones_like(tau)
    return {
        pre + "shoulder_abd": 0.45 * ones,
        pre + "shoulder_flex": 0.6 * ones + depth,
        # mostly external rotation: internal rotation of a bent arm folds the hand into the chest
        pre + "shoulder_rot": p["rotation_amplitude"] * k * (0.3 + 0.7 * np.sin(0.7 * w * tau + ph[0])),
        pre + "elbow": 0.2 + p["elbow_amplitude"] * k * (1.0 - np.cos(1.5 * w * tau + ph[1])),
        pre + "clav_prot": 0.25 * depth,
        pre + "wrist_flex": 0.3 * np.sin(1.5 * w * tau + ph[1]),
        "spine_twist": -sgn * 0.15 * depth,
    }


def wave(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Raise one arm sideways, forearm up, and wave it in the frontal plane."""
    pre = _prefix(p["arm"])
    w = 2 * math.pi * p["rate_hz"] * _jitter(rng, RATE_VARIATION)
    amp = p["amplitude"] * _jitter(rng, AMPLITUDE_VARIATION)
    ones = np.ones_like(tau)
    return {
        pre + "shoulder_abd": (1.35 - ctx.neutral[pre + "shoulder_abd"]) * ones,
        pre + "shoulder_rot": 1.15 * ones,
        pre + "elbow": (1.5 - ctx.neutral[pre + "elbow"]) * ones + amp * np.sin(w * tau),
        pre + "clav_elev": 0.15 * ones,
        pre + "wrist_dev": 0.3 * np.sin(w * tau + 0.6),
        "neck_twist": 0.2 * (1.0 if p["arm"] == "left" else -1.0) * ones,
    }


def walk_in_place(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Marching on the spot: knees lift alternately, the arms swing in opposition."""
    theta = math.pi * p["step_rate_hz"] * _jitter(rng, RATE_VARIATION) * tau  # one stride = two steps
    lift = p["knee_lift"] * _jitter(rng, AMPLITUDE_VARIATION)
    out: Offsets = {}
    for pre, phase in (("l_", 0.0), ("r_", math.pi)):
        h = lift * smooth_pulse(theta + phase)
        # knee = 2h lifts the ankle straight up at first (thigh and shank are about equally long),
        # easing to 1.3h at the top; the ankle keeps the sole level.
        knee = h * (2.0 - 0.7 * h / lift)
        out[pre + "hip_flex"] = h
        out[pre + "knee"] = knee
        out[pre + "ankle"] = h - knee
    swing = p["arm_swing"] * np.sin(theta)
    out["r_shoulder_flex"], out["l_shoulder_flex"] = swing, -swing
    out["l_elbow"] = out["r_elbow"] = np.full_like(tau, 0.15)
    out["spine_twist"] = -0.2 * swing
    return out


def squat(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Squat down and up `repetitions` times, feet flat, pelvis and torso leaning forwards."""
    depth = p["depth"] * _jitter(rng, AMPLITUDE_VARIATION / 2)
    x = depth * 0.5 * (1.0 - np.cos(2 * math.pi * p["repetitions"] * tau / ctx.duration_s))
    pitch, thigh, shank = 0.35 * x, 1.25 * x, 0.42 * x  # pelvis lean, thigh and shank tilt (rad)
    out: Offsets = {"root_ry": pitch, "spine_flex": 0.25 * x, "neck_flex": -0.3 * x}
    for pre in ("l_", "r_"):
        out[pre + "hip_flex"] = thigh + pitch
        out[pre + "knee"] = thigh + shank
        out[pre + "ankle"] = -shank  # sole level: foot pitch = (hip_flex - pitch - knee) - ankle = 0
        out[pre + "shoulder_flex"] = 1.1 * x
        out[pre + "elbow"] = 0.2 * x
    return out


def kick(ctx: MotionContext, tau: np.ndarray, p: Mapping, rng: np.random.Generator) -> Offsets:
    """Front kick(s): chamber the knee, extend at the top, recoil; arms counter-balance."""
    k, s_ = _prefix(p["leg"]), _prefix("left" if p["leg"] == "right" else "right")
    height = p["height"] * _jitter(rng, AMPLITUDE_VARIATION)
    phi = p["repetitions"] * tau / ctx.duration_s
    up = np.sin(math.pi * phi) ** 2
    hip = height * up
    # near the floor knee = 2 hip lifts and sets the foot down vertically; in the air the knee
    # chambers (peak at a quarter kick) and is straight at the top
    knee = (1.0 - up) * 2.0 * hip + up * 0.9 * np.sin(2 * math.pi * phi) ** 2
    return {
        k + "hip_flex": hip,
        k + "knee": knee,
        # level sole while the foot leaves the floor (no toe digging in), pointed at full extension
        k + "ankle": (hip - knee) * (1.0 - up) + 0.5 * height * up,
        s_ + "knee": 0.12 * up,
        s_ + "ankle": -0.12 * up,
        "spine_flex": -0.15 * up,
        s_ + "shoulder_flex": 0.5 * up,
        k + "shoulder_flex": -0.4 * up,
        "l_shoulder_abd": 0.2 * up,
        "r_shoulder_abd": 0.2 * up,
    }


# --- declarations ----------------------------------------------------------------------------

def _p(default, lo=None, hi=None, unit="", doc="", choices=()) -> ParamSpec:
    return ParamSpec(default, lo, hi, tuple(choices), unit, doc)


_ARM = _p("right", choices=_SIDES, doc="which arm")

PRIMITIVE_LIST: tuple[Primitive, ...] = (
    Primitive("stand", "idle standing with small sway", ALL_MODELS, {
        "amplitude": _p(1.0, 0.0, 2.0, doc="sway scale (1 = natural)"),
        "rate_hz": _p(0.3, 0.05, 1.0, "Hz", "mean sway frequency"),
    }, stand, additive=True),
    Primitive("pivot", "turn back and forth in place about the vertical axis", FULL_BODIES, {
        "amplitude": _p(0.9, 0.1, 1.6, "rad", "peak yaw of the swing"),
        "rate_hz": _p(0.4, 0.1, 1.0, "Hz", "swings per second"),
    }, pivot),
    Primitive("turn", "a net turn in place, kept after the segment", FULL_BODIES, {
        "turns": _p(0.25, -1.0, 1.0, "rev", "revolutions, + = to the subject's left"),
    }, turn, persistent=True),
    Primitive("reach", "reach out towards or away from the camera with one arm", ALL_MODELS, {
        "direction": _p("toward", choices=("toward", "away"), doc="world +x (toward) or -x (away)"),
        "arm": _ARM,
        "elevation": _p(0.0, -0.6, 0.5, "rad", "hand height: angle of the upper arm above horizontal"),
        "extension": _p(0.95, 0.5, 1.0, doc="1 = straight elbow"),
    }, reach, ramp_s=0.8, max_ramp_fraction=0.4),
    Primitive("arm_bend_rotate", "elbow bending, upper-arm rotation, shoulder motion in depth", ALL_MODELS, {
        "arm": _ARM,
        "elbow_amplitude": _p(0.7, 0.2, 0.85, "rad", "half range of the elbow bend"),
        "rotation_amplitude": _p(0.6, 0.0, 1.0, "rad", "upper-arm rotation amplitude"),
        "depth_amplitude": _p(0.6, 0.0, 1.0, "rad", "forward/backward shoulder swing"),
        "rate_hz": _p(0.35, 0.1, 1.0, "Hz", "depth swings per second"),
    # A slow fade: the arm starts and ends far from the neutral pose (elbow up to ~2 rad), and a
    # 0.4 s fade moved the hand over 100 px per frame at 640x480, beyond any tracker's window.
    }, arm_bend_rotate, ramp_s=1.2, max_ramp_fraction=0.4),
    Primitive("walk_in_place", "marching on the spot", FULL_BODIES, {
        "step_rate_hz": _p(1.6, 0.6, 2.4, "Hz", "steps per second"),
        "knee_lift": _p(0.6, 0.2, 1.1, "rad", "peak hip flexion"),
        "arm_swing": _p(0.35, 0.0, 0.6, "rad", "shoulder swing amplitude"),
    }, walk_in_place),
    Primitive("squat", "squat down and up, feet flat", FULL_BODIES, {
        "depth": _p(0.7, 0.0, 1.0, doc="1 = thighs near horizontal"),
        "repetitions": _p(1, 1, 5, doc="squats in the segment"),
    }, squat),
    Primitive("wave", "raise one arm and wave", ALL_MODELS, {
        "arm": _ARM,
        "rate_hz": _p(1.5, 0.5, 3.0, "Hz", "waves per second"),
        "amplitude": _p(0.35, 0.1, 0.6, "rad", "elbow swing"),
    }, wave),
    Primitive("kick", "front kick(s) with one leg", FULL_BODIES, {
        "leg": _p("right", choices=_SIDES, doc="kicking leg"),
        "height": _p(0.8, 0.3, 1.2, "rad", "peak hip flexion"),
        "repetitions": _p(1, 1, 4, doc="kicks in the segment"),
    }, kick),
)

PRIMITIVES: Mapping[str, Primitive] = MappingProxyType({p.name: p for p in PRIMITIVE_LIST})
SOURCES: Mapping[str, Primitive] = MappingProxyType({**PRIMITIVES, BVH_PRIMITIVE.name: BVH_PRIMITIVE})
"""Everything a segment may name: the scripted primitives and recordings (a BVH clip)."""
