"""results/paper-claims.md: the paper's claims, what was measured, the verdicts and why.

Per claim: the paper's statement (quoted, with its section), the rule that decides it, every check
with its numbers (mean ± sample SD [min, max] over seeds) and result, and the verdict with its
reason. Then a table of every variant per scene at the suite's evaluation budget, the
flip-injection trials, and the failed jobs. The text depends only on the results (no clock), so
regenerating it from the same results gives the same file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from simbench.atomic import write_bytes
from simbench.studies.claims import (CLAIMS, EARLY_FRACTION, SAME_BUDGET_SLACK, TURN_ERROR_RATIO, WHOLE_TRACKED_FRAC,
                             Claim, Verdict, VerdictStatus)
from simbench.studies.claims_results import EVIDENCE, StudyResults
from simbench.studies.flip_injection import FlipOutcome, RecoverySummary, recovery_summary
from simbench.generation.posecheck import INTERPENETRATION_TOL_M
from simbench.stats import Stat
from simbench.suite import SuiteSpec

PAPER = ("C. Sminchisescu and B. Triggs, \"Estimating Articulated Human Motion With Covariance Scaled "
         "Sampling\", IJRR 22(6), 2003")
REPORT_FILE = "paper-claims.md"
_MARK = {VerdictStatus.REPRODUCED: "REPRODUCED", VerdictStatus.PARTLY: "PARTLY REPRODUCED",
         VerdictStatus.NOT_REPRODUCED: "NOT REPRODUCED", VerdictStatus.NOT_RUN: "NOT RUN"}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _budget_line(suite: SuiteSpec | None) -> str:
    if suite is None:
        return ""
    budgets = {v: o["budget"]["evals_per_frame"] for v, o in suite.overrides.items()
               if isinstance(o.get("budget"), dict) and "evals_per_frame" in o["budget"]}
    if not budgets:
        return "Budgets: each variant's own (tracker/variants/*.toml)."
    listed = ", ".join(f"{v} {n}" for v, n in sorted(budgets.items()))
    return (f"Budgets: every variant's own `budget.evals_per_frame` from tracker/variants/*.toml, overridden by "
            f"the suite for {listed} (objective evaluations per frame, a cap).")


def _claim_section(i: int, claim: Claim, verdict: Verdict) -> list[str]:
    lines = [f"## {i}. {claim.title}: {_MARK[verdict.status]}", "",
             f"Paper (section {claim.section}):", "", f"> {claim.statement}", "",
             f"Variants: {', '.join(claim.variants)}. Scenes: {', '.join(claim.scenes)}.", "",
             f"Rule: {claim.rule}.", "",
             "| scene | check | measured (mean ± SD [min, max] over seeds) | result |", "|---|---|---|---|"]
    for c in verdict.checks:
        measured = "<br>".join(f"{label}: {s.text()}" for label, s in c.measured) or "-"
        lines.append(f"| {c.scene} | {_cell(c.what)} | {_cell(measured)} | **{c.status.value}**: {_cell(c.detail)} |")
    lines += ["", f"**Verdict: {verdict.status.value}** ({verdict.reason}).", ""]
    return lines


def _median_lost_s(res: StudyResults, scene: str, variant: str) -> str:
    timing = res.timing.get(scene)
    jobs = res.ok(scene, variant)
    if timing is None or not jobs:
        return "n/a"
    lost = [j.metrics.get("first_lost_frame") for j in jobs]
    n_lost = sum(f is not None for f in lost)
    if not n_lost:
        return f"never ({len(jobs)})"
    t = np.median([timing.duration_s if f is None else f / timing.fps for f in lost])
    return f"{t:.2f} ({n_lost}/{len(jobs)} lost)"


def _budget_table(res: StudyResults) -> list[str]:
    cols = [("cost_evals_mean", "evals / frame", 0), ("mpjpe_root_mm", "MPJPE root-aligned mm", 1),
            ("pa_mpjpe_mm", "PA-MPJPE mm", 1), ("tracked_frac", "tracked", 3), ("flip_rate", "flip rate", 3),
            ("hypothesis_coverage", "coverage", 3), ("frame_time_median_s", "s / frame", 3)]
    lines = []
    for scene in res.scenes():
        lines += [f"### {scene}", "",
                  "| variant | seeds | " + " | ".join(h for _, h, _ in cols) +
                  " | first lost s (median) | interpenetrating frames |",
                  "|---|---:|" + "---:|" * (len(cols) + 2)]
        for v in res.variants():
            jobs = res.ok(scene, v)
            n_failed = sum(r.scene == scene and r.variant == v for r in res.failed)
            if not jobs and not n_failed:
                continue
            cells = []
            for key, _, digits in cols:
                s = res.stat(scene, v, key)
                cells.append("n/a" if not s.values else
                             f"{s.mean:.{digits}f}" + (f" ± {s.sd:.{digits}f}" if s.n > 1 else ""))
            pens = [j.penetration.any_mode_frac for j in jobs if j.penetration is not None]
            pen = Stat.of(pens)
            pen_cell = "n/a" if not pen.values else f"{pen.mean:.3f}" + (f" ± {pen.sd:.3f}" if pen.n > 1 else "")
            seeds = f"{len(jobs)}" + (f" (+{n_failed} failed)" if n_failed else "")
            lines.append(f"| {v} | {seeds} | " + " | ".join(cells) + f" | {_median_lost_s(res, scene, v)} | {pen_cell} |")
        lines.append("")
    return lines


def _ci(summary: RecoverySummary) -> str:
    lo, hi = summary.rate_ci
    return f"{summary.rate:.2f} [{lo:.2f}, {hi:.2f}]" if summary.trialled else "-"


def _flip_table(res: StudyResults) -> list[str]:
    if not res.flips:
        return ["No flip-injection trial has been run.", ""]
    lines = ["| scene | variant | trials (seeds x frames) | injected limbs | recovered within window | "
             "median frames to recover | recovery rate [95 % CI] | motion share | frozen baseline rate | "
             "not trialled (limb: why) |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for scene, variant in sorted({(f.scene, f.variant) for f in res.flips}):
        recs = [f for f in res.flips if f.scene == scene and f.variant == variant]
        limbs = [l for f in recs for l in f.limbs]
        trial = [l for l in limbs if l.outcome in EVIDENCE]
        rec = [l.frames_to_recover for l in trial
               if l.outcome is FlipOutcome.RECOVERED and l.frames_to_recover is not None]
        in_window = sum(f <= res.recover_window for f in rec)
        other = sorted({f"{'-'.join(l.limb)}: {(l.start if l.outcome is FlipOutcome.NO_TRIAL else l.outcome).value}"
                        for l in limbs if l not in trial})
        median = f"{np.median(rec):g}" if rec else "-"
        summ = recovery_summary(limbs)
        share = (lambda x: f"{x:.2f}") if summ.trialled else (lambda x: "-")
        lines.append(f"| {scene} | {variant} | {len(recs)} | {len(trial)} | {in_window}/{len(trial)} | {median} | "
                     f"{_ci(summ)} | {share(summ.motion_share)} | {share(summ.frozen_rate)} | "
                     f"{', '.join(other) or '-'} |")
    return lines + [""]


# The project's root: a suite file under it is shown relative to it, so the committed report does
# not name the machine's checkout.
_PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _shown_path(path) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(_PROJECT_ROOT)) if p.is_relative_to(_PROJECT_ROOT) else str(path)


def render_claims_report(res: StudyResults, verdicts: Sequence[Verdict], claims: Sequence[Claim] = CLAIMS,
                         suite: SuiteSpec | None = None) -> str:
    """The Markdown text of paper-claims.md (pure)."""
    n_ok, n_failed = len(res.jobs), len(res.failed)
    seeds = sorted({j.seed for j in res.jobs} | {r.seed for r in res.failed})
    suite_file = f"`{_shown_path(suite.path)}`" if suite is not None else f"`{res.suite}`"
    lines = ["# The paper's claims, reproduced", "",
             f"Claims of {PAPER}, sections 6-7, checked on the synthetic benchmark: suite {suite_file} "
             f"({n_ok} successful and {n_failed} failed jobs; scenes {', '.join(res.scenes()) or 'none'}; "
             f"seeds {', '.join(map(str, seeds)) or 'none'}).", "",
             "Regenerate with `simbench claims` (runs the suite resumably, the flip-injection trials and the "
             "interpenetration measurements, then writes this file); `simbench claims --report-only` rewrites it "
             "from the results already there.", ""]
    budget = _budget_line(suite)
    if budget:
        lines += [budget, ""]
    lines += ["## Summary", "", "| # | claim | verdict | why |", "|---|---|---|---|"]
    for i, (c, v) in enumerate(zip(claims, verdicts), 1):
        lines.append(f"| {i} | {_cell(c.title)} | **{v.status.value}** | {_cell(v.reason)} |")
    lines += ["", "A verdict is *reproduced* when every check ran and passed, *not reproduced* when every check "
              "that ran failed, *partly reproduced* otherwise, *not run* when no check could run. \"Clearly "
              "lower\" means lower by more than one standard error of the difference of the means over seeds.",
              ""]
    for i, (c, v) in enumerate(zip(claims, verdicts), 1):
        lines += _claim_section(i, c, v)
    lost = f"{suite.eval.lost_threshold_mm:g} mm" if suite is not None else "the suite's lost_threshold_mm"
    lines += ["## Every variant at the same budget", "",
              "Means ± sample SD over seeds. MPJPE root-aligned: 3D joint error after aligning the root joint; "
              f"tracked: fraction of frames with that error below {lost}; flip rate: fraction of "
              "(frame, limb) pairs pointing in depth whose depth sign is wrong; coverage: fraction of frames where "
              "some mode has every limb's depth sign right; interpenetrating frames: fraction of frames where a "
              f"live mode overlaps itself by more than {INTERPENETRATION_TOL_M * 1000:.0f} mm (MuJoCo contacts on "
              "the ground-truth subject's model).", ""]
    lines += _budget_table(res)
    lines += ["## Flip-injection trials", "",
              f"Each trial puts the listed limbs of the tracker's estimate at one frame (0 or later) on the wrong "
              f"side in depth, tracks on from there (simbench.studies.flip_injection) and counts the frames until "
              f"each limb's depth sign is right again for min_hold frames; window: {res.recover_window} frames. "
              "Recovery rate: recovered / (recovered + motion + not recovered) over the injected limbs through the "
              "end of the sequence, with its Wilson 95 % interval; motion: right again no sooner than the flipped "
              "state held still (the motion's doing, not the tracker's); frozen baseline rate: the fraction of "
              "those limbs whose flipped state held still ever comes right.", ""]
    lines += _flip_table(res)
    lines += ["## Thresholds", "",
              f"- early loss: first lost frame within the first {EARLY_FRACTION:.2f} of the sequence",
              f"- error growth in the turn: during / before >= {TURN_ERROR_RATIO}",
              f"- whole sequence: tracked fraction >= {WHOLE_TRACKED_FRAC} and no lost frame",
              f"- same budget: css uses at most {SAME_BUDGET_SLACK}x the baseline's evaluations per frame",
              f"- interpenetration: overlap deeper than {INTERPENETRATION_TOL_M * 1000:.0f} mm", ""]
    if res.failed:
        lines += ["## Failed jobs", ""] + [f"- {r.scene} seed {r.seed} {r.variant}: {r.error}" for r in res.failed] + [""]
    return "\n".join(lines)


def write_claims_report(path: str | Path, res: StudyResults, verdicts: Sequence[Verdict],
                        claims: Sequence[Claim] = CLAIMS, suite: SuiteSpec | None = None) -> Path:
    """Write paper-claims.md atomically; returns its path."""
    write_bytes(path, render_claims_report(res, verdicts, claims, suite).encode("utf-8"))
    return Path(path)
