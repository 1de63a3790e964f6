"""The paper's claims (Sminchisescu & Triggs 2003, sections 6-7) as checks on a results folder.

A Claim quotes the paper, names the scenes and variants it is about and the rule that decides it.
The rule is a set of checks (one per scene, or per compared pair); each check passes, fails or
could not run (a variant without a successful job, a measurement missing). A claim's Verdict is
REPRODUCED when every check ran and passed, NOT_REPRODUCED when every check that ran failed,
PARTLY otherwise, and NOT_RUN when none ran. Numbers are means and spreads over seeds; "clearly
lower" means lower by more than one standard error of the difference (just lower for one seed).
The results folder is read into a StudyResults by simbench.studies.claims_results.load_study.

What the paper shows qualitatively on real footage is measured here on synthetic sequences with
exact ground truth: loss of track is the root-aligned 3D error reaching the evaluator's
lost_threshold_mm, depth misreadings are depth-sign flips of limbs pointing in depth, and
physically infeasible poses are self-interpenetrations of the tracked modes measured with MuJoCo
contacts on the ground-truth subject's body model posed at each mode (simbench.studies.interpenetration).
A claim that does not reproduce is reported as such: the thresholds below are fixed in advance.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from simbench.studies.claims_results import EVIDENCE, JobView, SceneTiming, StudyResults
from simbench.studies.flip_injection import FlipOutcome
from simbench.generation.posecheck import INTERPENETRATION_TOL_M
from simbench.stats import Stat, clearly_lower, wilson_interval

# Thresholds, fixed before any result was seen.
EARLY_FRACTION = 1 / 3         # "early": within the first third of the sequence (paper: 6-28 %)
TURN_ERROR_RATIO = 1.5         # error during the turn at least this multiple of the error before it
WHOLE_TRACKED_FRAC = 0.95      # "tracks the whole sequence": at least this fraction of frames tracked
SAME_BUDGET_SLACK = 1.05       # css may use at most 5 % more evaluations per frame than a baseline
MAJORITY = 0.5                 # "in most seeds": at least this fraction of them

SINGLE_MODE = ("gaussian-single", "robust-single", "robust-single-limits")
SAME_BUDGET_BASELINES = ("condensation", "apf", "mht", "ss")


class VerdictStatus(str, enum.Enum):
    REPRODUCED = "reproduced"
    PARTLY = "partly reproduced"
    NOT_REPRODUCED = "not reproduced"
    NOT_RUN = "not run"


class CheckStatus(str, enum.Enum):
    PASS = "pass"
    FAIL = "fail"
    NOT_RUN = "not run"


@dataclass(frozen=True)
class Check:
    """One test of a claim. measured: (label, Stat) pairs shown in the report; rule: what passes;
    detail: why it passed, failed or did not run, with the deciding numbers."""

    scene: str
    what: str
    rule: str
    status: CheckStatus
    measured: tuple[tuple[str, Stat], ...]
    detail: str


@dataclass(frozen=True)
class FlipSpec:
    """The flip-injection trials a claim needs: `limbs` flipped at each of `frames` of `scene` (one
    trial per frame), for each of `variants`, on the suite's first `num_seeds` seeds."""

    scene: str
    limbs: tuple[tuple[str, str], ...]
    variants: tuple[str, ...]
    num_seeds: int
    frames: tuple[int, ...] = (0,)


@dataclass(frozen=True)
class Verdict:
    """A claim decided: its status, a one-line reason and every check with its numbers."""

    claim_id: str
    status: VerdictStatus
    reason: str
    checks: tuple[Check, ...]


def decide(checks: Sequence[Check]) -> tuple[VerdictStatus, str]:
    """Aggregate checks into a verdict (see the module docstring) and say why."""
    ran = [c for c in checks if c.status is not CheckStatus.NOT_RUN]
    passed = [c for c in ran if c.status is CheckStatus.PASS]
    missing = len(checks) - len(ran)
    tail = f"; {missing} of {len(checks)} could not run" if missing else ""
    if not ran:
        return VerdictStatus.NOT_RUN, f"none of the {len(checks)} checks could run"
    if len(passed) == len(checks):
        return VerdictStatus.REPRODUCED, f"all {len(checks)} checks pass"
    if not passed:
        return VerdictStatus.NOT_REPRODUCED, f"all {len(ran)} checks that ran fail{tail}"
    return VerdictStatus.PARTLY, f"{len(passed)} of {len(ran)} checks that ran pass{tail}"


@dataclass(frozen=True)
class Claim:
    """A claim of the paper: where it is made, what it says (quoted), the scenes and variants it
    is about, the metric rule that decides it and the function that applies the rule."""

    id: str
    title: str
    section: str
    statement: str
    scenes: tuple[str, ...]
    variants: tuple[str, ...]
    rule: str
    checks: Callable[["Claim", StudyResults], tuple[Check, ...]]
    flips: tuple[FlipSpec, ...] = ()

    def evaluate(self, results: StudyResults) -> Verdict:
        checks = self.checks(self, results)
        status, reason = decide(checks)
        return Verdict(self.id, status, reason, checks)


# ---- helpers shared by the checks -------------------------------------------------------------

def _missing(res: StudyResults, scene: str, variants: Sequence[str]) -> str | None:
    gone = [v for v in variants if not res.ok(scene, v)]
    return f"no successful job of {', '.join(gone)} on {scene}" if gone else None


def _not_run(scene: str, what: str, rule: str, detail: str) -> Check:
    return Check(scene, what, rule, CheckStatus.NOT_RUN, (), detail)


def _status(ok: bool) -> CheckStatus:
    return CheckStatus.PASS if ok else CheckStatus.FAIL


def _lost_s(job: JobView, timing: SceneTiming) -> float:
    """Time of the first lost frame, seconds; the sequence's duration when never lost."""
    f = job.metrics.get("first_lost_frame")
    return timing.duration_s if f is None else f / timing.fps


def _window_mean(err: np.ndarray, timing: SceneTiming, start_s: float, end_s: float) -> float | None:
    lo, hi = int(math.ceil(start_s * timing.fps - 1e-9)), int(math.ceil(end_s * timing.fps - 1e-9))
    seg = err[lo:min(hi, len(err))]
    return float(np.nanmean(seg)) if np.isfinite(seg).any() else None


def _compare(res: StudyResults, scene: str, what: str, key: str, better: str, worse: str, label: str,
             *, lower_is_worse: bool) -> Check:
    """`worse` does clearly worse than `better` on metric `key` (clearly lower if lower_is_worse)."""
    direction = "lower" if lower_is_worse else "higher"
    rule = f"{worse}'s {key} clearly {direction} than {better}'s (mean over seeds, gap > 1 SE)"
    gone = _missing(res, scene, (worse, better))
    if gone:
        return _not_run(scene, what, rule, gone)
    w, b = res.stat(scene, worse, key), res.stat(scene, better, key)
    measured = ((f"{worse} {label}", w), (f"{better} {label}", b))
    if not w.values or not b.values:
        return Check(scene, what, rule, CheckStatus.NOT_RUN, measured, f"{key} undefined for every seed")
    ok = clearly_lower(w, b) if lower_is_worse else clearly_lower(b, w)
    return Check(scene, what, rule, _status(ok), measured,
                 f"{worse} {w.mean:.3g} vs {better} {b.mean:.3g}: {'clearly ' + direction if ok else 'not clearly ' + direction}")


def _timing(res: StudyResults, scene: str) -> SceneTiming | None:
    return res.timing.get(scene)


# ---- the claims' checks -----------------------------------------------------------------------

def _gaussian_single_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for scene in claim.scenes:
        what = "gaussian-single loses track early"
        rule = f"mean first lost time <= {EARLY_FRACTION:.2f} of the sequence (never lost counts as the end)"
        timing, gone = _timing(res, scene), _missing(res, scene, ("gaussian-single",))
        if gone or timing is None:
            out.append(_not_run(scene, what, rule, gone or f"{scene} is not a built-in scene (no clock)"))
        else:
            lost = Stat.of([_lost_s(j, timing) for j in res.ok(scene, "gaussian-single")])
            limit = EARLY_FRACTION * timing.duration_s
            out.append(Check(scene, what, rule, _status(lost.mean <= limit),
                             (("gaussian-single first lost (s)", lost),),
                             f"first lost at {lost.mean:.2f} s on average; early means <= {limit:.2f} s "
                             f"of {timing.duration_s:.2f} s"))
        out.append(_compare(res, scene, "gaussian-single tracks fewer frames than css", "tracked_frac",
                            "css", "gaussian-single", "tracked fraction", lower_is_worse=True))
    return tuple(out)


def _robust_single_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for scene in claim.scenes:
        out.append(_compare(res, scene, "robust-single misreads limbs moving in depth (depth-sign flips)",
                            "flip_rate", "css", "robust-single", "depth-flip rate", lower_is_worse=False))
        timing, gone = _timing(res, scene), _missing(res, scene, ("robust-single",))
        jobs = res.ok(scene, "robust-single")
        if timing is not None and timing.turn is None:
            what, rule = "robust-single tracking fails", f"track lost in at least {MAJORITY:.0%} of the seeds"
            if gone:
                out.append(_not_run(scene, what, rule, gone))
                continue
            lost = Stat.of([_lost_s(j, timing) for j in jobs])
            k = sum(j.metrics.get("first_lost_frame") is not None for j in jobs)
            out.append(Check(scene, what, rule, _status(k >= MAJORITY * len(jobs)),
                             (("robust-single first lost (s)", lost),), f"lost in {k} of {len(jobs)} seeds"))
            continue
        what_a = "robust-single loses track during the turn"
        what_b = "robust-single's error grows in the turn"
        rule_b = f"mean over seeds of (error during the turn / error before it) >= {TURN_ERROR_RATIO}"
        if gone or timing is None:
            why = gone or f"{scene} is not a built-in scene (no clock)"
            out.append(_not_run(scene, what_a, "first lost frame inside the turn in most seeds", why))
            out.append(_not_run(scene, what_b, rule_b, why))
            continue
        t0, t1 = timing.turn
        rule_a = f"first lost frame inside the turn [{t0:.2f}, {t1:.2f}) s in at least {MAJORITY:.0%} of the seeds"
        lost_t = [_lost_s(j, timing) for j in jobs]
        inside = sum(t0 <= t < t1 and j.metrics.get("first_lost_frame") is not None for t, j in zip(lost_t, jobs))
        out.append(Check(scene, what_a, rule_a, _status(inside >= MAJORITY * len(jobs)),
                         (("robust-single first lost (s)", Stat.of(lost_t)),),
                         f"lost inside the turn in {inside} of {len(jobs)} seeds"))
        before = [_window_mean(j.error_mm, timing, 0.0, t0) for j in jobs]
        during = [_window_mean(j.error_mm, timing, t0, t1) for j in jobs]
        ratios = Stat.of([d / b for b, d in zip(before, during) if b and d is not None])
        measured = (("error before the turn (mm)", Stat.of(before)), ("error during the turn (mm)", Stat.of(during)),
                    ("during / before", ratios))
        if not ratios.values:
            out.append(Check(scene, what_b, rule_b, CheckStatus.NOT_RUN, measured,
                             "no seed has errors both before and during the turn"))
        else:
            out.append(Check(scene, what_b, rule_b, _status(ratios.mean >= TURN_ERROR_RATIO), measured,
                             f"error during the turn is {ratios.mean:.2f}x that before it"))
    return tuple(out)


def _css_nosi_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for scene in claim.scenes:
        what = "css-nosi's modes interpenetrate more often than css's"
        rule = (f"fraction of frames with a live mode overlapping itself by > {INTERPENETRATION_TOL_M * 1000:.0f} mm: "
                "css-nosi's above 0 and clearly above css's")
        gone = _missing(res, scene, ("css-nosi", "css"))
        if gone:
            out.append(_not_run(scene, what, rule, gone))
        else:
            pens = {v: [j.penetration for j in res.ok(scene, v)] for v in ("css-nosi", "css")}
            if any(p is None for ps in pens.values() for p in ps):
                out.append(_not_run(scene, what, rule, "interpenetration not measured for every seed "
                                                        "(needs track.npz and the sequence folder)"))
            else:
                nosi = Stat.of([p.any_mode_frac for p in pens["css-nosi"]])
                css = Stat.of([p.any_mode_frac for p in pens["css"]])
                depth = Stat.of([p.max_mm for p in pens["css-nosi"]])
                ok = nosi.mean > 0 and clearly_lower(css, nosi)
                out.append(Check(scene, what, rule, _status(ok),
                                 (("css-nosi interpenetrating frames", nosi), ("css interpenetrating frames", css),
                                  ("css-nosi deepest overlap (mm)", depth)),
                                 f"css-nosi {nosi.mean:.3f} vs css {css.mean:.3f} of frames"))
        out.append(_compare(res, scene, "with terminal consequences: css-nosi tracks fewer frames than css",
                            "tracked_frac", "css", "css-nosi", "tracked fraction", lower_is_worse=True))
    return tuple(out)


def _css_whole_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for scene in claim.scenes:
        jobs, gone = res.ok(scene, "css"), _missing(res, scene, ("css",))
        rule_a = f"mean tracked fraction >= {WHOLE_TRACKED_FRAC}"
        rule_b = "no lost frame in any seed"
        if gone:
            out += [_not_run(scene, "css tracks nearly every frame", rule_a, gone),
                    _not_run(scene, "css never loses track", rule_b, gone)]
            continue
        frac = res.stat(scene, "css", "tracked_frac")
        out.append(Check(scene, "css tracks nearly every frame", rule_a, _status(frac.mean >= WHOLE_TRACKED_FRAC),
                         (("css tracked fraction", frac),), f"tracked fraction {frac.mean:.3f}"))
        lost = [j.metrics.get("first_lost_frame") for j in jobs]
        n_lost = sum(f is not None for f in lost)
        out.append(Check(scene, "css never loses track", rule_b, _status(n_lost == 0),
                         (("css first lost frame (lost seeds)", Stat.of(lost)),),
                         f"lost in {n_lost} of {len(jobs)} seeds" + (f" (first at frame {min(f for f in lost if f is not None)})"
                                                                     if n_lost else "")))
    return tuple(out)


def _same_budget_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for scene in claim.scenes:
        for base in SAME_BUDGET_BASELINES:
            what = f"css beats {base} at the same budget"
            rule = (f"css's mpjpe_root_mm clearly lower than {base}'s and css's evaluations per frame "
                    f"<= {SAME_BUDGET_SLACK} x {base}'s")
            gone = _missing(res, scene, ("css", base))
            if gone:
                out.append(_not_run(scene, what, rule, gone))
                continue
            e_css, e_b = res.stat(scene, "css", "mpjpe_root_mm"), res.stat(scene, base, "mpjpe_root_mm")
            n_css, n_b = res.stat(scene, "css", "cost_evals_mean"), res.stat(scene, base, "cost_evals_mean")
            measured = (("css MPJPE root-aligned (mm)", e_css), (f"{base} MPJPE root-aligned (mm)", e_b),
                        ("css evaluations / frame", n_css), (f"{base} evaluations / frame", n_b))
            if not (e_css.values and e_b.values and n_css.values and n_b.values):
                out.append(Check(scene, what, rule, CheckStatus.NOT_RUN, measured, "a metric is undefined"))
                continue
            better, fair = clearly_lower(e_css, e_b), n_css.mean <= SAME_BUDGET_SLACK * n_b.mean
            why = (f"css {e_css.mean:.1f} mm vs {base} {e_b.mean:.1f} mm "
                   f"({'clearly lower' if better else 'not clearly lower'}); evaluations/frame "
                   f"{n_css.mean:.0f} vs {n_b.mean:.0f}{'' if fair else ': css used more'}")
            out.append(Check(scene, what, rule, _status(better and fair), measured, why))
    return tuple(out)


def _limb_outcomes(res: StudyResults, scene: str, variant: str) -> tuple[list[float], list[float]]:
    """(per trial limb 1/0 recovered within the window, frames to recover of the recovered ones)."""
    hits, frames = [], []
    for rec in res.flips:
        if rec.scene != scene or rec.variant != variant:
            continue
        for l in rec.limbs:
            if l.outcome not in EVIDENCE:
                continue
            ok = (l.outcome is FlipOutcome.RECOVERED and l.frames_to_recover is not None
                  and l.frames_to_recover <= res.recover_window)
            hits.append(1.0 if ok else 0.0)
            if ok:
                frames.append(float(l.frames_to_recover))
    return hits, frames


def _flip_checks(claim: Claim, res: StudyResults) -> tuple[Check, ...]:
    out = []
    for spec in claim.flips:
        for multi in ("css", "css-kj"):
            for single in SINGLE_MODE:
                out.append(_flip_check(res, spec.scene, multi, single))
    return tuple(out)


def _flip_check(res: StudyResults, scene: str, multi: str, single: str) -> Check:
    what = f"{multi} recovers from an injected depth flip more often or faster than {single}"
    rule = (f"fraction of injected limbs recovered within {res.recover_window} frames higher, "
            "or equal (and > 0) with a lower median recovery time")
    (h_m, f_m), (h_s, f_s) = _limb_outcomes(res, scene, multi), _limb_outcomes(res, scene, single)
    if not h_m or not h_s:
        gone = [v for v, h in ((multi, h_m), (single, h_s)) if not h]
        return _not_run(scene, what, rule, f"no flip trial with an injected limb for {', '.join(gone)}")
    rm, rs = float(np.mean(h_m)), float(np.mean(h_s))
    fm, fs = (float(np.median(f)) if f else math.inf for f in (f_m, f_s))
    ok = rm > rs or (rm == rs and rm > 0 and fm < fs)
    (lm, um), (ls, us) = wilson_interval(int(sum(h_m)), len(h_m)), wilson_interval(int(sum(h_s)), len(h_s))
    return Check(scene, what, rule, _status(ok),
                 ((f"{multi} recovered", Stat.of(h_m)), (f"{single} recovered", Stat.of(h_s)),
                  (f"{multi} frames to recover", Stat.of(f_m)), (f"{single} frames to recover", Stat.of(f_s))),
                 f"recovered {rm:.2f} [95 % CI {lm:.2f}, {um:.2f}] vs {rs:.2f} [{ls:.2f}, {us:.2f}] of "
                 f"{len(h_m)} / {len(h_s)} injected limbs; median frames {fm:g} vs {fs:g}")


SCENES = ("arm-clutter", "body-pivot-clutter", "body-complex-dark")
# The limbs claim 6 flips (and `simbench bench flips`): the arm that moves in depth, both arms of the body.
ARM_FLIP_LIMBS = (("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"))
BODY_FLIP_LIMBS = (("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"))
BODY_SCENES = ("body-pivot-clutter", "body-complex-dark")

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "gaussian-single-loses-track", "The Gaussian single-mode tracker loses track early", "6.1, 6.2",
        "The Gaussian single mode tracker manages to track 2D fronto-parallel motions in moderate clutter, "
        "although it gradually slips out of registration when the arm passes the strong edges of the white "
        "pillar (0.5 and 2.2 s for the arm sequence and 0.3 s for the human body sequence). Any significant "
        "motion in depth is untrackable. [...] it eventually loses track after 0.5 s.",
        SCENES, ("gaussian-single", "css"),
        f"per scene: gaussian-single's first lost frame lies in the first {EARLY_FRACTION:.2f} of the sequence "
        "(mean over seeds), and its tracked fraction is clearly below css's",
        _gaussian_single_checks),
    Claim(
        "robust-single-fronto-parallel", "The robust single-mode tracker misreads motion in depth and fails in the turn",
        "6.1, 6.2",
        "The robust single mode tracker tracks fronto-parallel motions reasonably well even in clutter, but "
        "quickly loses track during in-depth motions, which it tends to misinterpret as fronto-parallel ones. "
        "[...] It eventually loses track during the turn.",
        SCENES, ("robust-single", "css"),
        "per scene: robust-single's depth-flip rate (limbs pointing in depth) clearly above css's; on the "
        f"turning scenes its first lost frame falls inside the turn in most seeds and its error during the turn "
        f"is >= {TURN_ERROR_RATIO}x that before it; on the arm scene it loses track in most seeds",
        _robust_single_checks),
    Claim(
        "css-nosi-interpenetrates", "Without non-self-intersection the modes converge to interpenetrating poses",
        "6.1, 6.2",
        "The robust multimode tracker with joint limits is able to track quite well but, as body "
        "non-self-intersection constraints are not enforced, the modes occasionally converge to physically "
        "infeasible configurations (Figure 12(g)) with terminal consequences for tracking. [...] the fist "
        "eventually collapses into the body if non-self-intersection constraints are not present.",
        BODY_SCENES, ("css-nosi", "css"),
        "per full-body scene: css-nosi's fraction of frames with a live mode interpenetrating (MuJoCo contacts on "
        f"the GT subject's model, overlap > {INTERPENETRATION_TOL_M * 1000:.0f} mm) is above zero and clearly above "
        "css's, and its tracked fraction is clearly below css's",
        _css_nosi_checks),
    Claim(
        "css-tracks-whole-sequence", "CSS tracks the whole sequence without failure", "6.1, 6.2",
        "The robust joint-limit-consistent CSS multimode tracker tracks the motion of the entire arm and body "
        "sequence without failure. [...] the robust fully constrained multimode tracker is able to deal with "
        "significantly more complex motions and tracks the full sequence without failure (Figure 11).",
        SCENES, ("css",),
        f"per scene: css's mean tracked fraction >= {WHOLE_TRACKED_FRAC} and no lost frame in any seed",
        _css_whole_checks),
    Claim(
        "css-beats-baselines-same-budget", "CSS beats CONDENSATION, APF, MHT and spherical sampling at the same budget",
        "6.1, 7, 9",
        "Our experiments on real sequences show that this is significantly more effective than using inflated "
        "dynamical noise estimates as in previous approaches, because it concentrates the samples on low-cost "
        "points, rather than points that are simply nearby irrespective of cost. [With MHT-style sampling] the "
        "track survived further into the turn, but was lost at 0.7 s when the depth variation became larger. "
        "[...] CSS finds significantly more minima, and also places samples at positions of significantly lower "
        "cost, than SS.",
        SCENES, ("css",) + SAME_BUDGET_BASELINES,
        "per scene and baseline: css's root-aligned MPJPE clearly lower than the baseline's while css uses at most "
        f"{SAME_BUDGET_SLACK}x the baseline's cost evaluations per frame",
        _same_budget_checks),
    Claim(
        "css-recovers-from-flips", "CSS recovers from a wrong kinematic (depth) solution; single-mode trackers do not",
        "1.1, 4.2",
        "The tracker may have been gradually misled over a period of time, and it is essential that it should be "
        "able to jump far enough to recover before tracking fails entirely. [...] In summary, in multimodal "
        "problems, sample-based Bayesian trackers often get trapped into following incorrect local minima, and "
        "some form of explicit local (but not too local) search must be included to rescue them.",
        ("arm-clutter", "body-pivot-clutter"), ("css", "css-kj") + SINGLE_MODE,
        "flip-injection trials (arm-clutter: upper arm and forearm, at frames 0, 50, 100 and 150; "
        "body-pivot-clutter: both upper arms and forearms, at frames 0, 20, 40 and 60; put on the wrong side "
        "in depth in the tracker's own estimate there, on the suite's first four seeds, all of them when it has fewer): css and css-kj "
        "each recover a larger fraction of the injected limbs within the suite's recover_window than each "
        "single-mode tracker (or as many, sooner)",
        _flip_checks,
        (FlipSpec("arm-clutter", ARM_FLIP_LIMBS, ("css", "css-kj") + SINGLE_MODE, 4, (0, 50, 100, 150)),
         FlipSpec("body-pivot-clutter", BODY_FLIP_LIMBS, ("css", "css-kj") + SINGLE_MODE, 4, (0, 20, 40, 60)))),
)


def evaluate_claims(results: StudyResults, claims: Sequence[Claim] = CLAIMS) -> tuple[Verdict, ...]:
    """Every claim's verdict on `results`, in the order of `claims`."""
    return tuple(c.evaluate(results) for c in claims)
