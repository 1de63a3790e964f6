"""Smooth time profiles for motion composition (pure, vectorised).

minimum_jerk(s) is the quintic 10s^3 - 15s^4 + 6s^5: it goes 0 -> 1 on [0, 1] with zero velocity
and acceleration at both ends, so anything faded in or out with it keeps bounded, continuous
velocities and accelerations.
"""

from __future__ import annotations

import numpy as np


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk 0 -> 1 profile of s, clamped outside [0, 1]."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def envelope(t: np.ndarray, start: float, duration: float, ramp: float, *, hold_after: bool = False) -> np.ndarray:
    """Weight in [0, 1] of a segment [start, start + duration] at times t (s): minimum-jerk ramps of
    `ramp` seconds inside both ends; with `hold_after`, stays 1 from the end of the ramp-in onwards."""
    t = np.asarray(t, dtype=float)
    if ramp <= 0:
        raise ValueError("ramp must be > 0")
    rise = minimum_jerk((t - start) / ramp)
    if hold_after:
        return rise
    return rise * minimum_jerk((start + duration - t) / ramp)


def smooth_pulse(x: np.ndarray) -> np.ndarray:
    """max(0, sin x)^3: a one-sided periodic bump with continuous first and second derivatives."""
    return np.maximum(0.0, np.sin(x)) ** 3
