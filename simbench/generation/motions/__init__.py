"""Scripted motions for the generator: a registry of parametrised primitives and their composition.

    PRIMITIVES["reach"].params        # name -> ParamSpec(default, lo, hi | choices)
    PRIMITIVES["reach"].models        # body models it supports
    PRIMITIVES["reach"].resolve({...})  # defaults filled in, MotionError on bad values
    synthesize(spec, props, [MotionSegment("pivot", 0.0, 3.0, {"amplitude": 1.0})],
               fps, num_frames, rng, facing_yaw=0.0)  # -> (T, ndof) qpos, kinematic playback

Primitives live in primitives.py, envelopes in envelope.py, blending and grounding in compose.py.
"""

from simbench.generation.motions.compose import LIMIT_MARGIN_RAD, ground, neutral_pose, synthesize
from simbench.generation.motions.params import MotionContext, MotionError, MotionSegment, ParamSpec, Primitive
from simbench.generation.motions.primitives import PRIMITIVES

__all__ = [
    "PRIMITIVES", "LIMIT_MARGIN_RAD", "MotionContext", "MotionError", "MotionSegment", "ParamSpec", "Primitive",
    "ground", "neutral_pose", "synthesize",
]
