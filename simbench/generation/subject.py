"""Random subjects: body proportions drawn around the standard humanoid of tracker.skeleton.

A subject is a stature, one length scale per segment group and one flesh scale (3 semi-axes) per
body. Everything is drawn from the generator passed in, symmetrically (a left/right body pair is
one draw, mirrored), and clipped so the body itself stays within +-MAX_DEVIATION of the standard
humanoid. Loose clothing is worn on top of that body: it inflates the girth (the two semi-axes
across the segment) of the torso and limb flesh and may exceed the clip.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from tracker.skeleton import SEGMENT_GROUPS, SKELETONS, STANDARD_STATURE_M, Proportions

MAX_DEVIATION = 0.10
MAX_LOOSE_CLOTHING = 0.3
STATURE_LIMITS_M = (STANDARD_STATURE_M * (1 - MAX_DEVIATION), STANDARD_STATURE_M * (1 + MAX_DEVIATION))

# Bodies that clothing covers (torso and limbs; not head, hands or feet), by pair name.
# The clavicle is left out: its long axis is y, so "girth" would lengthen it.
_CLOTHED = ("pelvis", "torso", "upper_arm", "forearm", "thigh", "shin")


def _pair_names() -> tuple[tuple[str, bool], ...]:
    """(name without side prefix, is a left/right pair) for every body of every registered skeleton."""
    names: dict[str, bool] = {}
    for spec in SKELETONS.values():
        for b in spec.bodies:
            sided = b.name.startswith(("l_", "r_"))
            names[b.name[2:] if sided else b.name] = sided
    return tuple(names.items())


_PAIRS = _pair_names()


def _check_range(name: str, value: float, lo: float, hi: float) -> float:
    value = float(value)
    if not np.isfinite(value) or not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value!r}")
    return value


def draw_proportions(
    rng: np.random.Generator,
    *,
    stature_range: tuple[float, float] = (1.60, 1.90),
    length_variation: float = 0.05,
    flesh_variation: float = 0.08,
    loose_clothing: float = 0.0,
) -> Proportions:
    """A random subject: stature uniform in `stature_range` (metres), group lengths and per-body
    flesh semi-axes each scaled by a uniform factor in 1 +- `length_variation` / `flesh_variation`
    (clipped to 1 +- MAX_DEVIATION); `loose_clothing` in [0, 0.3] then multiplies the girth of
    torso and limb flesh by (1 + loose_clothing). Left and right bodies get the same draw.

    Draw order is fixed (stature, groups in SEGMENT_GROUPS order, flesh in body-pair order), so a
    seed always gives the same subject. Raises ValueError naming the argument and its allowed range.
    """
    if len(stature_range) != 2:
        raise ValueError(f"stature_range must be (low, high) in metres, got {stature_range!r}")
    lo_s, hi_s = STATURE_LIMITS_M
    s_lo = _check_range("stature_range low", stature_range[0], lo_s, hi_s)
    s_hi = _check_range("stature_range high", stature_range[1], s_lo, hi_s)
    length_variation = _check_range("length_variation", length_variation, 0.0, MAX_DEVIATION)
    flesh_variation = _check_range("flesh_variation", flesh_variation, 0.0, MAX_DEVIATION)
    loose_clothing = _check_range("loose_clothing", loose_clothing, 0.0, MAX_LOOSE_CLOTHING)

    clip = (1 - MAX_DEVIATION, 1 + MAX_DEVIATION)
    stature = float(rng.uniform(s_lo, s_hi))
    group_scales = np.clip(1 + rng.uniform(-length_variation, length_variation, len(SEGMENT_GROUPS)), *clip)
    pair_scales = np.clip(1 + rng.uniform(-flesh_variation, flesh_variation, (len(_PAIRS), 3)), *clip)

    clothing = np.array([1 + loose_clothing, 1 + loose_clothing, 1.0])  # x, y across the segment; z along
    flesh: dict[str, tuple[float, float, float]] = {}
    for (pair, sided), scale in zip(_PAIRS, pair_scales):
        scale = scale * clothing if pair in _CLOTHED else scale
        names = (f"l_{pair}", f"r_{pair}") if sided else (pair,)
        for n in names:
            flesh[n] = tuple(float(x) for x in scale)
    return Proportions(
        stature=stature,
        lengths=MappingProxyType({g: float(s) for g, s in zip(SEGMENT_GROUPS, group_scales)}),
        flesh=MappingProxyType(flesh),
    )

