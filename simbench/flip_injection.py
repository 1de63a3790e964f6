"""The flip-injection trial: start a tracker with chosen limbs reflected in depth, measure recovery.

Monocular projection cannot tell a limb sloped towards the camera from its mirror image sloped away
(the paper's kinematic-jump ambiguity). The trial takes the tracker's own initialization (what the
user's first-frame clicks give) and puts each chosen limb on the wrong side of the ground truth in
depth: a limb the initialization has right is flipped about its parent joint with
tracker.search.kinematic_jumps.flip_limb (same image projection, other depth sign); one it already
has wrong is left so. The sequence is then tracked from there with the variant's usual seeds and
scored: for each limb, how many frames the tracker took to bring its depth sign back. (The ground
truth only chooses the start; the tracker never sees it.)
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from simbench.atomic import write_json, write_npz
from simbench.evaluation import EvalConfig, EvalResult, evaluate
from simbench.metrics import depth_sign_right, scored_limbs
from simbench.seeding import rng as seeded_rng
from tracker.errors import InputError

SCHEMA_VERSION = 1


class FlipStart(str, enum.Enum):
    """How a chosen limb was put on the wrong side at frame 0."""

    INJECTED = "injected"                # the initialization had it right: flipped
    ALREADY_FLIPPED = "already_flipped"  # the initialization had it wrong already: left so
    IMPOSSIBLE = "impossible"            # no flip within the joint limits (or in front of the camera)
    IN_IMAGE_PLANE = "in_image_plane"    # the GT limb is near the image plane at frame 0: no wrong side


class FlipOutcome(str, enum.Enum):
    """What happened to one injected limb."""

    RECOVERED = "recovered"          # its depth sign is right at some scored frame
    NOT_RECOVERED = "not_recovered"  # wrong at every scored frame
    NOT_SCORED = "not_scored"        # the GT limb never leaves the image plane
    NO_TRIAL = "no_trial"            # it could not be put on the wrong side (see FlipStart)


@dataclass(frozen=True)
class LimbRecovery:
    """One chosen limb. first_scored: first frame where its GT depth sign counts (None: never);
    frames_to_recover: the first frame whose estimate has the right depth sign (0: the first
    frame's search already fixed it; None unless recovered)."""

    limb: tuple[str, str]
    start: FlipStart
    outcome: FlipOutcome
    first_scored: int | None
    frames_to_recover: int | None


@dataclass(frozen=True)
class FlipTrial:
    """A flip-injection trial: per-limb recovery and the whole track's evaluation.

    start_joints_cam: (J, 3) joints of the state the tracker started from, metres, camera frame.
    """

    variant: str
    seed: int
    limbs: tuple[LimbRecovery, ...]
    start_joints_cam: np.ndarray
    evaluation: EvalResult

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "variant": self.variant,
            "seed": self.seed,
            "limbs": [{"limb": list(l.limb), "start": l.start.value, "outcome": l.outcome.value,
                       "first_scored": l.first_scored,
                       "frames_to_recover": l.frames_to_recover} for l in self.limbs],
            "start_joints_cam": np.round(self.start_joints_cam, 5).tolist(),
            "metrics": dict(self.evaluation.metrics),
        }


def limb_recovery(state: np.ndarray, limb: tuple[str, str], start: FlipStart) -> LimbRecovery:
    """Recovery of one limb from its (T,) flip state (1 flipped, 0 right, -1 not scored); pure."""
    scored = np.flatnonzero(state >= 0)
    first = int(scored[0]) if scored.size else None
    if start not in (FlipStart.INJECTED, FlipStart.ALREADY_FLIPPED):
        return LimbRecovery(limb, start, FlipOutcome.NO_TRIAL, first, None)
    if first is None:
        return LimbRecovery(limb, start, FlipOutcome.NOT_SCORED, None, None)
    right = np.flatnonzero(state == 0)
    if not right.size:
        return LimbRecovery(limb, start, FlipOutcome.NOT_RECOVERED, first, None)
    return LimbRecovery(limb, start, FlipOutcome.RECOVERED, first, int(right[0]))


def run_flip_trial(seq_dir: str | Path, variant: str, limbs: Sequence[tuple[str, str]], out_dir: str | Path,
                   *, seed: int, overrides: Mapping | None = None,
                   eval_config: EvalConfig = EvalConfig()) -> FlipTrial:
    """Track `seq_dir` with `variant` from its initialization with `limbs` (parent, child joint names,
    from meta.json's limbs) flipped in depth; writes track.npz and flip_trial.json into `out_dir`."""
    from simbench.sequence import load_ground_truth
    from simbench.track_output import StartFrom, track_arrays
    from tracker.problem import ImageTrackingProblem, InitialState
    from tracker.search.kinematic_jumps import flip_limb
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import build_tracker, load_variant

    sequence = load_sequence_input(seq_dir)
    config = load_variant(variant, overrides)
    names = [tuple(l) for l in sequence.limbs]
    for l in limbs:
        if tuple(l) not in names:
            raise InputError("--limbs", "limb", f"pairs of meta.json's limbs ({', '.join('-'.join(n) for n in names)})")
    # The same streams as track_output.run_variant, so that no flip reproduces `simbench track`.
    problem = ImageTrackingProblem(sequence, config.objective, rng=seeded_rng(seed, "tracker", "initialization"))
    init = problem.initial_state()
    lower, upper = problem.bounds
    gt0 = load_ground_truth(seq_dir).joints_cam[:1]
    x = np.array(init.x, float)
    starts = []
    for parent, child in limbs:
        pair = np.array([[sequence.joint_names.index(parent), sequence.joint_names.index(child)]])
        if not scored_limbs(gt0, pair, eval_config.min_dz_frac)[0, 0]:
            starts.append(FlipStart.IN_IMAGE_PLANE)
            continue
        if not depth_sign_right(problem.joints_cam(x)[None], gt0, pair)[0, 0]:
            starts.append(FlipStart.ALREADY_FLIPPED)
            continue
        flipped = flip_limb(problem, x, tuple(pair[0]), lower, upper)
        # The inverse kinematics stops at the joint limits: a flip it cannot reach does not count.
        if flipped is None or depth_sign_right(problem.joints_cam(flipped)[None], gt0, pair)[0, 0]:
            starts.append(FlipStart.IMPOSSIBLE)
            continue
        starts.append(FlipStart.INJECTED)
        x = flipped
    tracker = build_tracker(config, StartFrom(problem, InitialState(x, init.cov)), seeded_rng(seed, "tracker"))
    result = tracker.run()
    out_dir = Path(out_dir)
    write_npz(out_dir / "track.npz", **track_arrays(result, config))
    ev = evaluate(seq_dir, out_dir / "track.npz", eval_config)
    recoveries = tuple(
        limb_recovery(ev.flips.state[:, list(ev.limbs).index(tuple(l))], tuple(l), start)
        for l, start in zip(limbs, starts)
    )
    trial = FlipTrial(config.name, seed, recoveries, problem.joints_cam(x), ev)
    write_json(out_dir / "flip_trial.json", trial.to_json())
    return trial
