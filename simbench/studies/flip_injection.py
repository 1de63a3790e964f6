"""The flip-injection trial: put chosen limbs of a tracker's estimate on the wrong side in depth, measure recovery.

Monocular projection cannot tell a limb sloped towards the camera from its mirror image sloped away
(the paper's kinematic-jump ambiguity). The trial injects the error at frame k (`at_frame`): the
variant tracks frames 0..k as `simbench track` does (same seed streams; at k = 0 its start is the
initialization's best hypothesis), and in its estimate at frame k each chosen limb it has right is
flipped about its parent joint with tracker.depth_flip.flip_limb (same image projection, other depth
sign); one it already has wrong is left so. A fresh tracker of the variant, started from that state
(with the initialization's covariance, no alternatives), tracks frames k..T-1
(ImageTrackingProblem.from_frame; its own seed stream, named for the trial). The track written covers
the whole sequence (frames before k from the unflipped steps) and is scored as usual; recovery is
counted from frame k: for each limb, how many frames after k the tracker took to bring its depth
sign back and hold it for min_hold scored frames. The flipped state held still from frame k on is
scored alike: a limb whose true depth sign changes as it swings through the image plane comes
"back" whatever the tracker does, so a recovery no sooner than the frozen state's is the motion's
(FlipOutcome.MOTION), not the tracker's. (The ground truth only chooses which limbs to flip and
scores; the tracker never sees it.)
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from simbench.atomic import write_json, write_npz
from simbench.evaluation.evaluation import EvalConfig, EvalResult, evaluate
from simbench.evaluation.metrics import depth_flips, depth_sign_right, scored_limbs
from simbench.seeding import rng as seeded_rng
from simbench.stats import wilson_interval
from tracker.errors import InputError

SCHEMA_VERSION = 1
FLIP_FILE = "flip_trial.json"  # a trial's record, beside its track.npz


class FlipStart(str, enum.Enum):
    """How a chosen limb was put on the wrong side at the injection frame."""

    INJECTED = "injected"                # put on the wrong side: flipped, or swung there by a flipped parent
    ALREADY_FLIPPED = "already_flipped"  # the tracker's estimate had it wrong already (and still has): left so
    IMPOSSIBLE = "impossible"            # no flip within the joint limits (or in front of the camera)
    IN_IMAGE_PLANE = "in_image_plane"    # the GT limb is near the image plane at that frame: no wrong side


class FlipOutcome(str, enum.Enum):
    """What happened to one injected limb."""

    RECOVERED = "recovered"          # the tracker brought its depth sign back and held it
    MOTION = "motion"                # right again, but no sooner than the flipped start held still
    NOT_RECOVERED = "not_recovered"  # never right for min_hold scored frames in a row
    NOT_SCORED = "not_scored"        # the GT limb never leaves the image plane
    NO_TRIAL = "no_trial"            # it could not be put on the wrong side (see FlipStart)


@dataclass(frozen=True)
class LimbRecovery:
    """One chosen limb; frames count from the injection frame (0: the injection frame itself).
    first_scored: first frame where its GT depth sign counts (None: never);
    frames_to_recover: the first frame of the first run of min_hold scored frames whose estimate has
    the right depth sign (0: the first frame's search already fixed it; None unless right again);
    frozen_frames_to_recover: the same for the flipped start held still, whose "recoveries" are the
    motion's (the true limb swinging through the image plane), not a tracker's."""

    limb: tuple[str, str]
    start: FlipStart
    outcome: FlipOutcome
    first_scored: int | None
    frames_to_recover: int | None
    frozen_frames_to_recover: int | None = None

    def to_json(self) -> dict:
        return {"limb": list(self.limb), "start": self.start.value, "outcome": self.outcome.value,
                "first_scored": self.first_scored, "frames_to_recover": self.frames_to_recover,
                "frozen_frames_to_recover": self.frozen_frames_to_recover}

    @staticmethod
    def from_json(doc: Mapping) -> "LimbRecovery":
        """The limb as to_json wrote it (KeyError, ValueError, TypeError if it is not). Trials
        written before frozen_frames_to_recover was measured lack it: None."""
        parent, child = doc["limb"]
        return LimbRecovery((str(parent), str(child)), FlipStart(doc["start"]), FlipOutcome(doc["outcome"]),
                            doc["first_scored"], doc["frames_to_recover"], doc.get("frozen_frames_to_recover"))


@dataclass(frozen=True)
class FlipTrial:
    """A flip-injection trial: per-limb recovery and the whole track's evaluation.

    at_frame: the injection frame k; start_joints_cam: (J, 3) joints of the flipped state the fresh
    tracker started from at frame k, metres, camera frame.
    """

    variant: str
    seed: int
    limbs: tuple[LimbRecovery, ...]
    start_joints_cam: np.ndarray
    evaluation: EvalResult
    at_frame: int = 0

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "variant": self.variant,
            "seed": self.seed,
            "at_frame": self.at_frame,
            "limbs": [l.to_json() for l in self.limbs],
            "start_joints_cam": np.round(self.start_joints_cam, 5).tolist(),
            "metrics": dict(self.evaluation.metrics),
        }


def _held_right(state: np.ndarray, min_hold: int) -> int | None:
    """First frame of the first run of `min_hold` scored frames (state >= 0, unscored ones skipped)
    whose sign is right (state 0); None if there is none."""
    scored = np.flatnonzero(state >= 0)
    right = state[scored] == 0
    for k in range(len(scored) - min_hold + 1):
        if right[k:k + min_hold].all():
            return int(scored[k])
    return None


def limb_recovery(state: np.ndarray, limb: tuple[str, str], start: FlipStart, *, min_hold: int = 1,
                  frozen_state: np.ndarray | None = None) -> LimbRecovery:
    """Recovery of one limb from its (T,) flip state (1 flipped, 0 right, -1 not scored); pure.

    Recovered: the right sign held for `min_hold` scored frames in a row. frozen_state: the same
    limb's state for the flipped start held still; a recovery no sooner than the frozen start's
    is the motion's (FlipOutcome.MOTION), not evidence of the tracker.
    """
    scored = np.flatnonzero(state >= 0)
    first = int(scored[0]) if scored.size else None
    if start not in (FlipStart.INJECTED, FlipStart.ALREADY_FLIPPED):
        return LimbRecovery(limb, start, FlipOutcome.NO_TRIAL, first, None)
    frozen = None if frozen_state is None else _held_right(np.asarray(frozen_state), min_hold)
    if first is None:
        return LimbRecovery(limb, start, FlipOutcome.NOT_SCORED, None, None, frozen)
    back = _held_right(np.asarray(state), min_hold)
    if back is None:
        return LimbRecovery(limb, start, FlipOutcome.NOT_RECOVERED, first, None, frozen)
    outcome = FlipOutcome.MOTION if frozen is not None and frozen <= back else FlipOutcome.RECOVERED
    return LimbRecovery(limb, start, outcome, first, back, frozen)


def _limb_index(ev: EvalResult, limbs: Sequence[tuple[str, str]]) -> np.ndarray:
    """(L, 2) joint indices of the chosen limbs in the evaluation's joint order."""
    names = list(ev.joint_names)
    return np.array([[names.index(p), names.index(c)] for p, c in limbs], int).reshape(-1, 2)


# Injected limbs whose outcome says something about the tracker or the motion: the denominator of a
# recovery rate (NOT_SCORED and NO_TRIAL limbs say nothing).
TRIALLED = (FlipOutcome.RECOVERED, FlipOutcome.MOTION, FlipOutcome.NOT_RECOVERED)


@dataclass(frozen=True)
class RecoverySummary:
    """Recovery of the injected limbs of some trials (FlipStart.INJECTED, outcome in TRIALLED).

    rate = recovered / trialled and rate_ci its Wilson 95 % interval; motion_share: the fraction
    that came right no sooner than the frozen state (FlipOutcome.MOTION); frozen_rate: the fraction
    whose flipped state held still ever holds the right sign (the motion's recoveries);
    median_frames: frames from the injection to the tracker's recovery, over the recovered limbs
    (NaN if none). Rates are NaN when nothing was trialled.
    """

    trialled: int
    recovered: int
    motion: int
    rate: float
    rate_ci: tuple[float, float]
    motion_share: float
    frozen_rate: float
    median_frames: float


def recovery_summary(limbs: Sequence[LimbRecovery]) -> RecoverySummary:
    """The RecoverySummary of `limbs` (pure)."""
    tried = [l for l in limbs if l.start is FlipStart.INJECTED and l.outcome in TRIALLED]
    n = len(tried)
    rec = [l for l in tried if l.outcome is FlipOutcome.RECOVERED]
    motion = sum(l.outcome is FlipOutcome.MOTION for l in tried)
    frozen = sum(l.frozen_frames_to_recover is not None for l in tried)
    share = (lambda k: k / n) if n else (lambda k: float("nan"))
    frames = [l.frames_to_recover for l in rec if l.frames_to_recover is not None]
    return RecoverySummary(n, len(rec), motion, share(len(rec)), wilson_interval(len(rec), n), share(motion),
                           share(frozen), float(np.median(frames)) if frames else float("nan"))


def _shifted(frames: Sequence, k: int) -> list:
    """FrameEstimates or StepStats of a problem that starts at sequence frame k, renumbered to it."""
    return [dataclasses.replace(f, t=f.t + k) for f in frames]


def run_flip_trial(seq_dir: str | Path, variant: str, limbs: Sequence[tuple[str, str]], out_dir: str | Path,
                   *, seed: int, at_frame: int = 0, overrides: Mapping | None = None,
                   eval_config: EvalConfig = EvalConfig()) -> FlipTrial:
    """Track `seq_dir` with `variant`, with `limbs` (parent, child joint names, from meta.json's
    limbs) of its estimate at frame `at_frame` flipped in depth (see the module docstring); writes
    track.npz and flip_trial.json into `out_dir`."""
    from simbench.sequence import load_ground_truth
    from simbench.track_output import track_arrays, variant_tracker
    from tracker.depth_flip import flip_limb
    from tracker.problem import InitialState
    from tracker.search.base import TrackResult
    from tracker.sequence_input import load_sequence_input
    from tracker.variants import build_tracker, load_variant

    sequence = load_sequence_input(seq_dir)
    config = load_variant(variant, overrides)
    names = [tuple(l) for l in sequence.limbs]
    for l in limbs:
        if tuple(l) not in names:
            raise InputError("--limbs", "limb", f"pairs of meta.json's limbs ({', '.join('-'.join(n) for n in names)})")
    k = int(at_frame)
    if not 0 <= k < sequence.num_frames:
        raise InputError("at_frame", "at_frame", f"a frame of the sequence, 0..{sequence.num_frames - 1}")
    # The same streams as track_output.run_variant, so that the frames before k reproduce `simbench track`.
    unflipped = variant_tracker(sequence, config, seed=seed)
    problem = unflipped.problem
    init = problem.initial_state()
    lower, upper = problem.bounds
    before: list = []
    before_stats: list = []
    if k == 0:
        x = np.array(init.x, float)
    else:
        before = [unflipped.step(t) for t in range(k + 1)]
        before_stats = list(unflipped.stats)
        x = np.array(before[-1].estimate_x, float)
    gt = load_ground_truth(seq_dir).joints_cam
    gtk = gt[k:k + 1]
    estimate = problem.joints_cam(x)[None]
    starts = []
    for parent, child in limbs:
        pair = np.array([[sequence.joint_names.index(parent), sequence.joint_names.index(child)]])
        if not scored_limbs(gtk, pair, eval_config.min_dz_frac)[0, 0]:
            starts.append(FlipStart.IN_IMAGE_PLANE)
            continue
        # Flipping a parent limb swings its children with it: what counts is where the limb is now,
        # and whether the tracker had put it there or an earlier flip of this trial did.
        if not depth_sign_right(problem.joints_cam(x)[None], gtk, pair)[0, 0]:
            tracker_wrong = not depth_sign_right(estimate, gtk, pair)[0, 0]
            starts.append(FlipStart.ALREADY_FLIPPED if tracker_wrong else FlipStart.INJECTED)
            continue
        flipped = flip_limb(problem, x, tuple(pair[0]), lower, upper)
        # The inverse kinematics stops at the joint limits: a flip it cannot reach does not count.
        if flipped is None or depth_sign_right(problem.joints_cam(flipped)[None], gtk, pair)[0, 0]:
            starts.append(FlipStart.IMPOSSIBLE)
            continue
        starts.append(FlipStart.INJECTED)
        x = flipped
    # Frame 0's trial keeps the run's own stream (its tracks predate mid-sequence trials); a later
    # one gets a stream of its own, so that no trial's draws depend on another's.
    rng = seeded_rng(seed, "tracker") if k == 0 else seeded_rng(seed, "tracker", "flip", f"frame-{k}")
    after = build_tracker(config, problem.from_frame(k, InitialState(x, init.cov)), rng)
    rest = after.run()
    result = TrackResult(tuple(before[:k] + _shifted(rest.frames, k)),
                         tuple(before_stats[:k] + _shifted(rest.stats, k)))
    out_dir = Path(out_dir)
    write_npz(out_dir / "track.npz", **track_arrays(result, config))
    ev = evaluate(seq_dir, out_dir / "track.npz", eval_config)
    start_joints = problem.joints_cam(x)
    # The flipped state held still from frame k on, scored the same way: what the motion alone does.
    frozen = depth_flips(np.repeat(start_joints[None], len(gt) - k, axis=0), gt[k:],
                         _limb_index(ev, limbs), eval_config.min_dz_frac, eval_config.min_hold).state
    recoveries = tuple(
        limb_recovery(ev.flips.state[k:, list(ev.limbs).index(tuple(l))], tuple(l), start,
                      min_hold=eval_config.min_hold, frozen_state=frozen[:, i])
        for i, (l, start) in enumerate(zip(limbs, starts))
    )
    trial = FlipTrial(config.name, seed, recoveries, start_joints, ev, k)
    write_json(out_dir / FLIP_FILE, trial.to_json())
    return trial
