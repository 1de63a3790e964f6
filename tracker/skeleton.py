"""Body-model topology shared by the generator and the tracker: one place for the skeleton facts.

A skeleton is a tree of rigid bodies. Each body has an offset from its parent, the joints that move
it (in MuJoCo's order: slides then hinges, applied left to right, axes in the body frame), one
ellipsoidal flesh part, and keypoints. Every length is a fraction of stature and belongs to the
*segment group* of the body it is attached to, so a subject is (stature, per-group length scale,
per-body flesh scale). Left and right bodies share a group: proportions are symmetric by design.

Frames: MuJoCo world, z up; the subject faces +x, its left is +y. With all joint angles at zero
the subject stands upright, arms hanging at the sides, feet pointing forward.

Lengths follow the Drillis & Contini anthropometric table (as reproduced in D. A. Winter,
*Biomechanics and Motor Control of Human Movement*): hip (greater trochanter) height 0.530 H,
knee 0.285 H, ankle 0.039 H, shoulder (acromion) 0.818 H, shoulder width 0.259 H, upper arm
0.186 H, forearm 0.146 H, hand 0.108 H, foot length 0.152 H.

The tracker builds its kinematics from this module; simbench builds its MJCF from it. Joint ranges
are anatomical, in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Mapping

# numpy is imported inside the few functions that make arrays: the tables themselves are plain
# Python, so the CLI's parser reads the body models' names (SKELETONS) without the numeric stack.
if TYPE_CHECKING:
    import numpy as np

STANDARD_STATURE_M = 1.75

SEGMENT_GROUPS = (
    "pelvis", "thorax", "head", "clavicle", "upper_arm", "forearm", "hand", "thigh", "shank", "foot",
)


@dataclass(frozen=True)
class JointSpec:
    """One degree of freedom. `kind` is 'slide' (metres) or 'hinge' (radians); `axis` in the body frame.

    `range` is None only for the root's DOFs (unlimited); `stabilise` marks the hard-to-observe DOFs
    (clavicles, spine) that get a sticky prior in the tracker.
    """

    name: str
    kind: str
    axis: tuple[float, float, float]
    range: tuple[float, float] | None
    stabilise: bool = False


@dataclass(frozen=True)
class BodySpec:
    """A rigid body: `pos` offset in the parent frame (fraction of stature, scaled by the parent's group).

    `flesh_center` and `flesh_semi_axes` (fractions of stature, body frame) describe the body's
    ellipsoidal flesh; both scale with the body's own `group`.
    """

    name: str
    parent: str | None
    group: str
    pos: tuple[float, float, float]
    joints: tuple[JointSpec, ...]
    flesh_center: tuple[float, float, float]
    flesh_semi_axes: tuple[float, float, float]


@dataclass(frozen=True)
class KeypointSpec:
    """A named 3D joint centre: a point fixed in `body` (fraction of stature, scaled by the body's group)."""

    name: str
    body: str
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class SkeletonSpec:
    """A whole body model. `base_pos` places a root body that has no joints (arm8's fixed torso).

    `adjacent` lists body pairs (besides parent/child) whose flesh touches by construction and so is
    excluded from interpenetration checks. `feet` names each foot's (ankle, toe) keypoints, both on
    the foot's body with the toe on the sole (empty for models without feet): the stance prior of
    tracker.initialization reads them.
    """

    name: str
    description: str
    bodies: tuple[BodySpec, ...]
    keypoints: tuple[KeypointSpec, ...]
    limbs: tuple[tuple[str, str], ...]
    base_pos: tuple[float, float, float]
    adjacent: tuple[tuple[str, str], ...] = ()
    feet: tuple[tuple[str, str], ...] = ()

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        """All DOFs in model order (depth-first body order, then each body's joint order)."""
        return tuple(j for b in self.bodies for j in b.joints)

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def root_keypoint(self) -> str:
        """The first keypoint on the root body (the pelvis of the full bodies)."""
        return next(k.name for k in self.keypoints if k.body == self.bodies[0].name)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Keypoint names: the J joints of meta.json, gt.npz and track.npz, in this order."""
        return tuple(k.name for k in self.keypoints)

    @property
    def ndof(self) -> int:
        return len(self.joints)

    def body(self, name: str) -> BodySpec:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) joint limits, shape (ndof,); +-inf for the root DOFs."""
        import numpy as np

        lo = np.array([-np.inf if j.range is None else j.range[0] for j in self.joints])
        hi = np.array([np.inf if j.range is None else j.range[1] for j in self.joints])
        return lo, hi


def _mirror_axis(axis: tuple[float, float, float]) -> tuple[float, float, float]:
    # A rotation axis is a pseudo-vector: reflecting y -> -y maps (ax, ay, az) to (-ax, ay, -az).
    ax, ay, az = axis
    return (-ax if ax else 0.0, ay, -az if az else 0.0)


def _mirror_vec(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (v[0], -v[1] if v[1] else 0.0, v[2])


def _hinge(name: str, axis, lo: float, hi: float, stabilise: bool = False) -> JointSpec:
    return JointSpec(name, "hinge", tuple(float(a) for a in axis), (lo, hi), stabilise)


def _side(spec_left: list[BodySpec], kps_left: list[KeypointSpec]) -> tuple[list, list]:
    """The right-side mirror image of left-side bodies and keypoints ('l_' -> 'r_')."""
    def rn(n: str | None) -> str | None:
        return None if n is None else (("r_" + n[2:]) if n.startswith("l_") else n)

    bodies = [
        BodySpec(
            rn(b.name), rn(b.parent), b.group, _mirror_vec(b.pos),
            tuple(JointSpec(rn(j.name), j.kind, _mirror_axis(j.axis), j.range, j.stabilise) for j in b.joints),
            _mirror_vec(b.flesh_center), b.flesh_semi_axes,
        )
        for b in spec_left
    ]
    kps = [KeypointSpec(rn(k.name), rn(k.body), _mirror_vec(k.pos)) for k in kps_left]
    return bodies, kps


# --- anthropometric layout (fractions of stature) ---------------------------------------------
_HIP_H = 0.530
_LUMBAR = 0.10           # spine joint above the hip-joint line
_THORAX = 0.818 - _HIP_H - _LUMBAR   # spine joint to neck base (shoulder height)
_HEAD = 1.0 - 0.818      # neck base to top of head
_HIP_HALF = 0.055        # hip-joint centres, half separation
_SC = (0.0, 0.02, 0.165)             # sternoclavicular joint in the thorax frame
_SHOULDER = (0.0, 0.13, 0.175)       # glenohumeral joint centre in the thorax frame
_UPPER_ARM, _FOREARM, _HAND = 0.186, 0.146, 0.108
_THIGH, _SHANK, _ANKLE_H = _HIP_H - 0.285, 0.285 - 0.039, 0.039


def _arm_left(parent: str, wrist_dofs: bool, clav_range=((-0.2, 0.5), (-0.3, 0.4))) -> tuple[list, list]:
    (e_lo, e_hi), (p_lo, p_hi) = clav_range
    clav = BodySpec(
        "l_clavicle", parent, "clavicle", _SC,
        (_hinge("l_clav_elev", (1, 0, 0), e_lo, e_hi, True), _hinge("l_clav_prot", (0, 0, -1), p_lo, p_hi, True)),
        (0.0, 0.055, 0.005), (0.022, 0.055, 0.02),
    )
    upper = BodySpec(
        "l_upper_arm", "l_clavicle", "upper_arm",
        (_SHOULDER[0] - _SC[0], _SHOULDER[1] - _SC[1], _SHOULDER[2] - _SC[2]),
        (
            _hinge("l_shoulder_abd", (1, 0, 0), -0.4, 2.8),
            _hinge("l_shoulder_flex", (0, -1, 0), -0.9, 2.8),
            _hinge("l_shoulder_rot", (0, 0, 1), -1.4, 1.4),
        ),
        (0.0, 0.0, -_UPPER_ARM / 2), (0.028, 0.028, _UPPER_ARM / 2 + 0.005),
    )
    fore = BodySpec(
        "l_forearm", "l_upper_arm", "forearm", (0.0, 0.0, -_UPPER_ARM),
        (_hinge("l_elbow", (0, -1, 0), 0.0, 2.6),),
        (0.0, 0.0, -_FOREARM / 2), (0.024, 0.024, _FOREARM / 2 + 0.004),
    )
    wrist = (
        (_hinge("l_wrist_flex", (0, -1, 0), -1.0, 1.0), _hinge("l_wrist_dev", (1, 0, 0), -0.4, 0.5))
        if wrist_dofs else ()
    )
    hand = BodySpec(
        "l_hand", "l_forearm", "hand", (0.0, 0.0, -_FOREARM), wrist,
        (0.0, 0.0, -0.05), (0.028, 0.012, 0.052),
    )
    kps = [
        KeypointSpec("l_shoulder", "l_upper_arm", (0.0, 0.0, 0.0)),
        KeypointSpec("l_elbow", "l_forearm", (0.0, 0.0, 0.0)),
        KeypointSpec("l_wrist", "l_hand", (0.0, 0.0, 0.0)),
    ]
    return [clav, upper, fore, hand], kps


def _leg_left() -> tuple[list, list]:
    thigh = BodySpec(
        "l_thigh", "pelvis", "thigh", (0.0, _HIP_HALF, 0.0),
        (
            _hinge("l_hip_flex", (0, -1, 0), -0.5, 2.0),
            _hinge("l_hip_abd", (1, 0, 0), -0.5, 0.8),
            _hinge("l_hip_rot", (0, 0, 1), -0.7, 0.7),
        ),
        (0.0, 0.0, -0.12), (0.045, 0.045, 0.13),
    )
    shin = BodySpec(
        "l_shin", "l_thigh", "shank", (0.0, 0.0, -_THIGH),
        (_hinge("l_knee", (0, 1, 0), 0.0, 2.5),),
        (0.0, 0.0, -0.12), (0.035, 0.035, 0.125),
    )
    foot = BodySpec(
        "l_foot", "l_shin", "foot", (0.0, 0.0, -_SHANK),
        (_hinge("l_ankle", (0, 1, 0), -0.5, 0.8),),
        (0.045, 0.0, -0.021), (0.075, 0.03, 0.018),
    )
    kps = [
        KeypointSpec("l_hip", "l_thigh", (0.0, 0.0, 0.0)),
        KeypointSpec("l_knee", "l_shin", (0.0, 0.0, 0.0)),
        KeypointSpec("l_ankle", "l_foot", (0.0, 0.0, 0.0)),
        KeypointSpec("l_toe", "l_foot", (0.12, 0.0, -_ANKLE_H)),
    ]
    return [thigh, shin, foot], kps


def _torso(parent: str | None, pos, joints) -> BodySpec:
    return BodySpec("torso", parent, "thorax", pos, joints, (0.0, 0.0, 0.10), (0.065, 0.095, 0.11))


def _head(joints) -> BodySpec:
    return BodySpec("head", "torso", "head", (0.0, 0.0, _THORAX), joints, (0.01, 0.0, 0.11), (0.058, 0.05, 0.072))


_ROOT_JOINTS = (
    JointSpec("root_tx", "slide", (1.0, 0.0, 0.0), None),
    JointSpec("root_ty", "slide", (0.0, 1.0, 0.0), None),
    JointSpec("root_tz", "slide", (0.0, 0.0, 1.0), None),
    JointSpec("root_rz", "hinge", (0.0, 0.0, 1.0), None),
    JointSpec("root_ry", "hinge", (0.0, 1.0, 0.0), None),
    JointSpec("root_rx", "hinge", (1.0, 0.0, 0.0), None),
)
_SPINE = (
    _hinge("spine_flex", (0, 1, 0), -0.4, 0.9, True),
    _hinge("spine_lat", (1, 0, 0), -0.45, 0.45, True),
    _hinge("spine_twist", (0, 0, 1), -0.6, 0.6, True),
)
_NECK = (
    _hinge("neck_flex", (0, 1, 0), -0.6, 0.8),
    _hinge("neck_lat", (1, 0, 0), -0.5, 0.5),
    _hinge("neck_twist", (0, 0, 1), -1.1, 1.1),
)


def _full_body(name: str, description: str, clavicles: bool) -> SkeletonSpec:
    pelvis = BodySpec("pelvis", None, "pelvis", (0.0, 0.0, 0.0), _ROOT_JOINTS, (0.0, 0.0, 0.03), (0.06, 0.095, 0.06))
    arm_l, arm_kl = _arm_left("torso", wrist_dofs=False)
    if not clavicles:
        arm_l[0] = BodySpec(arm_l[0].name, arm_l[0].parent, arm_l[0].group, arm_l[0].pos, (),
                            arm_l[0].flesh_center, arm_l[0].flesh_semi_axes)
    leg_l, leg_kl = _leg_left()
    arm_r, arm_kr = _side(arm_l, arm_kl)
    leg_r, leg_kr = _side(leg_l, leg_kl)
    bodies = [pelvis, _torso("pelvis", (0.0, 0.0, _LUMBAR), _SPINE), _head(_NECK)]
    bodies += arm_l + arm_r + leg_l + leg_r
    kps = [
        KeypointSpec("pelvis", "pelvis", (0.0, 0.0, 0.0)),
        KeypointSpec("spine", "torso", (0.0, 0.0, 0.0)),
        KeypointSpec("neck", "head", (0.0, 0.0, 0.0)),
        KeypointSpec("head_top", "head", (0.0, 0.0, _HEAD)),
    ] + arm_kl + arm_kr + leg_kl + leg_kr
    limbs = [("spine", "neck"), ("neck", "head_top")]
    for s in "lr":
        limbs += [(f"{s}_shoulder", f"{s}_elbow"), (f"{s}_elbow", f"{s}_wrist"),
                  (f"{s}_hip", f"{s}_knee"), (f"{s}_knee", f"{s}_ankle"), (f"{s}_ankle", f"{s}_toe")]
    adjacent = (("l_thigh", "r_thigh"), ("l_clavicle", "r_clavicle"), ("l_clavicle", "head"),
                ("r_clavicle", "head"), ("l_upper_arm", "torso"), ("r_upper_arm", "torso"))
    return SkeletonSpec(name, description, tuple(bodies), tuple(kps), tuple(limbs), (0.0, 0.0, 0.0), adjacent,
                        (("l_ankle", "l_toe"), ("r_ankle", "r_toe")))


def _arm8() -> SkeletonSpec:
    torso = _torso(None, (0.0, 0.0, 0.0), ())
    head = _head(())
    arm_l, arm_kl = _arm_left("torso", wrist_dofs=True)
    arm_r, arm_kr = _side(arm_l, arm_kl)
    kps = [
        KeypointSpec("spine", "torso", (0.0, 0.0, 0.0)),
        KeypointSpec("neck", "head", (0.0, 0.0, 0.0)),
    ] + arm_kr + [KeypointSpec("r_hand_tip", "r_hand", (0.0, 0.0, -_HAND))]
    limbs = (("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("r_wrist", "r_hand_tip"))
    return SkeletonSpec(
        "arm8", "8-DOF right arm (clavicle 2, shoulder 3, elbow 1, wrist 2) on a fixed torso",
        (torso, head, *arm_r), tuple(kps), limbs, (0.0, 0.0, _HIP_H + _LUMBAR),
        (("r_upper_arm", "torso"), ("r_clavicle", "head"), ("r_clavicle", "torso")),
    )


SKELETONS: Mapping[str, SkeletonSpec] = MappingProxyType({
    "body34": _full_body(
        "body34", "34-DOF full body: root 6, spine 3, neck 3, clavicles 2+2, shoulders 3+3, elbows, hips 3+3, knees, ankles",
        clavicles=True),
    "body30": _full_body("body30", "30-DOF full body: body34 without the clavicle DOFs", clavicles=False),
    "arm8": _arm8(),
})


def skeleton(name: str) -> SkeletonSpec:
    """The registered skeleton `name`; KeyError lists the choices."""
    try:
        return SKELETONS[name]
    except KeyError:
        raise KeyError(f"unknown body model {name!r}; choose from {', '.join(SKELETONS)}") from None


@dataclass(frozen=True)
class Proportions:
    """A subject's size: stature (metres) and a length scale per segment group (1.0 = standard).

    `flesh` maps a body name to a scale of its flesh semi-axes (3,), 1.0 = standard.
    """

    stature: float = STANDARD_STATURE_M
    lengths: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    flesh: Mapping[str, tuple[float, float, float]] = field(default_factory=lambda: MappingProxyType({}))

    def length_scale(self, group: str) -> float:
        return float(self.lengths.get(group, 1.0))

    def flesh_scale(self, body: str) -> np.ndarray:
        import numpy as np

        return np.asarray(self.flesh.get(body, (1.0, 1.0, 1.0)), dtype=float)


@dataclass(frozen=True)
class BodyGeometry:
    """Metric geometry of one body for a subject: child offset, flesh ellipsoid, all in metres, body frame."""

    pos: np.ndarray          # (3,) offset in the parent frame
    flesh_center: np.ndarray  # (3,)
    flesh_semi_axes: np.ndarray  # (3,)


def body_geometry(spec: SkeletonSpec, props: Proportions) -> dict[str, BodyGeometry]:
    """Metric offsets and flesh of every body of `spec` for the subject `props` (pure)."""
    import numpy as np

    out = {}
    for b in spec.bodies:
        parent_scale = props.stature * (props.length_scale(spec.body(b.parent).group) if b.parent else 1.0)
        own = props.stature * props.length_scale(b.group)
        pos = np.asarray(b.pos, float) * parent_scale if b.parent else np.asarray(spec.base_pos, float) * props.stature
        out[b.name] = BodyGeometry(pos, np.asarray(b.flesh_center) * own,
                                   np.asarray(b.flesh_semi_axes) * own * props.flesh_scale(b.name))
    return out


def keypoint_offsets(spec: SkeletonSpec, props: Proportions) -> np.ndarray:
    """(J, 3) keypoint positions in their bodies' frames, metres."""
    import numpy as np

    return np.array([
        np.asarray(k.pos, float) * props.stature * props.length_scale(spec.body(k.body).group)
        for k in spec.keypoints
    ])
