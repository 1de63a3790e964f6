"""Kinematic jumps: depth-flip hypotheses a mixture tracker adds to its pool (the css-kj variant).

Each of the best modes gets one seed per limb, the limb flipped in depth (tracker.depth_flip); the
tracker re-optimizes each seed on the image objective and keeps it if it is better.
"""

from __future__ import annotations

import numpy as np

from tracker.depth_flip import flip_limb
from tracker.problem import TrackingProblem


def jump_seeds(problem: TrackingProblem, modes_x: np.ndarray, rng: np.random.Generator, lower: np.ndarray,
               upper: np.ndarray, iterations: int) -> list[np.ndarray]:
    """Flip seeds for every mode (M, D) and every limb, limbs in a random order per mode.

    The random order spreads a budget that runs out before the last seed evenly over the limbs.
    """
    seeds = []
    for x in modes_x:
        for k in rng.permutation(len(problem.limbs)):
            flipped = flip_limb(problem, x, problem.limbs[k], lower, upper, iterations)
            if flipped is not None:
                seeds.append(flipped)
    return seeds
