"""The claims study: what `simbench claims` runs beyond the suite itself, resumably.

After the suite's jobs (simbench.runner.run_suite), the claims need two more things, both stored
under results/<suite>/claims/ so that the job folders stay as the runner wrote them:
- flip-injection trials (simbench.studies.flip_injection.run_flip_trial) for each claim with a FlipSpec,
  one folder per (scene, seed, variant, injection frame), written through a staging folder (complete or absent);
  a finished trial is skipped on a rerun;
- self-interpenetration measurements of the tracked modes (simbench.studies.interpenetration.track_penetration),
  cached per job and redone only when the job was rerun.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

from simbench.atomic import staging_dir
from simbench.studies.claims import CLAIMS, Claim
from simbench.evaluation.evaluation import EvalConfig
from simbench.studies.flip_injection import FLIP_FILE, run_flip_trial
from simbench.studies.interpenetration import read_penetration, track_penetration, write_penetration
from simbench.layout import flip_dir, penetration_path, sequence_dir, sequence_ready
from simbench.runner import (TRACK_FILE, WORKER_RETRIES, JobStatus, LocalPool, Outcome, WorkerDied, error_line,
                             load_results, real_generate)
from simbench.suite import SuiteSpec
from tracker.errors import InputError


@dataclass(frozen=True)
class FlipJob:
    """One flip-injection trial to run (plain values: it travels to a worker process); at_frame:
    the injection frame."""

    scene: str
    seed: int
    variant: str
    limbs: tuple[tuple[str, str], ...]
    seq_dir: Path
    out_dir: Path
    overrides: Mapping
    eval: EvalConfig
    at_frame: int = 0


@dataclass(frozen=True)
class FlipRun:
    """What happened to one trial: done, skipped (finished before) or failed, with the error."""

    job: FlipJob
    outcome: Outcome
    error: str | None


def flip_jobs(suite: SuiteSpec, suite_root: Path, sequences: Path, claims: Sequence[Claim] = CLAIMS
              ) -> tuple[FlipJob, ...]:
    """The trials the claims ask for: each FlipSpec's variants and injection frames on the suite's
    first seeds."""
    out = []
    for spec in (f for claim in claims for f in claim.flips):
        for seed in suite.seeds[:spec.num_seeds]:
            for v in spec.variants:
                for k in spec.frames:
                    out.append(FlipJob(spec.scene, seed, v, spec.limbs, sequence_dir(sequences, spec.scene, seed),
                                       flip_dir(suite_root, spec.scene, seed, v, k), dict(suite.overrides.get(v, {})),
                                       suite.eval, k))
    return tuple(out)


def run_flip_job(job: FlipJob) -> str | None:
    """Worker body: one trial into a staging folder that becomes job.out_dir on success; returns
    the error line of a failing trial (None: done) rather than raising it, as the runner's jobs do."""
    try:
        with staging_dir(job.out_dir, force=True) as tmp:
            run_flip_trial(job.seq_dir, job.variant, job.limbs, tmp, seed=job.seed, at_frame=job.at_frame,
                           overrides=dict(job.overrides) or None, eval_config=job.eval)
    except Exception as exc:  # a failing trial is reported, the others go on
        return error_line(exc)
    return None


def run_flip_trials(jobs: Sequence[FlipJob], *, workers: int | None = None,
                    generate: Callable[[str, Path, int], None] = real_generate,
                    on_result: Callable[[FlipRun, int, int], None] | None = None) -> tuple[FlipRun, ...]:
    """Run the unfinished trials on the runner's local pool; a failing trial is reported, not
    raised. A worker that dies fails only its trial, which is retried once in a fresh worker
    (runner.WORKER_RETRIES)."""
    results: list[FlipRun] = []

    def report(r: FlipRun) -> None:
        results.append(r)
        if on_result is not None:
            on_result(r, len(results), len(jobs))

    todo = []
    for job in jobs:
        if (job.out_dir / FLIP_FILE).is_file():
            report(FlipRun(job, Outcome.SKIPPED, None))
        else:
            todo.append(job)
    for seq in sorted({(j.scene, j.seed, j.seq_dir) for j in todo}):
        if not sequence_ready(seq[2]):
            generate(seq[0], seq[2], seq[1])
    if not todo:
        return tuple(results)
    pool = LocalPool(workers)
    interrupted = True
    try:
        handles = {pool.submit(run_flip_job, j): (j, 1) for j in todo}
        while pool.pending():
            handle, error, exc = pool.next_done()
            job, attempt = handles.pop(handle)
            if isinstance(exc, WorkerDied) and attempt <= WORKER_RETRIES:
                handles[pool.submit(run_flip_job, job)] = (job, attempt + 1)
                continue
            error = error_line(exc) if exc is not None else error
            report(FlipRun(job, Outcome.DONE if error is None else Outcome.FAILED, error))
        interrupted = False
    finally:
        pool.close(cancel=interrupted)
    return tuple(results)


@dataclass(frozen=True)
class PenetrationRun:
    """Interpenetration measurements: how many were measured now, reused from the cache, or could
    not be measured (missing track or sequence), with the reasons."""

    measured: int
    cached: int
    skipped: tuple[str, ...]


def measure_penetrations(suite_root: Path, eval_config: EvalConfig, variants: Sequence[str] | None = None
                         ) -> PenetrationRun:
    """Measure (or reuse) the interpenetration of every successful job of `variants` (default all)."""
    measured, cached, skipped = 0, 0, []
    for row in load_results(suite_root):
        if row.status is not JobStatus.OK or (variants is not None and row.variant not in variants):
            continue
        path = penetration_path(suite_root, row.scene, row.seed, row.variant)
        finished = row.record.get("finished_at")
        if read_penetration(path, finished) is not None:
            cached += 1
            continue
        seq = Path(str(row.record.get("sequence_dir", "")))
        track = row.job_dir / TRACK_FILE
        if not (track.is_file() and sequence_ready(seq)):
            skipped.append(f"{row.scene} seed {row.seed} {row.variant}: no track.npz or sequence at {seq}")
            continue
        try:
            pen = track_penetration(track, seq, w_min=eval_config.w_min)
        except InputError as exc:
            skipped.append(f"{row.scene} seed {row.seed} {row.variant}: {exc}")
            continue
        write_penetration(path, pen, finished)
        measured += 1
    return PenetrationRun(measured, cached, tuple(skipped))
