"""Run a suite's jobs on a local process pool or a Ray cluster, resumably.

Each job (scene, seed, variant) tracks one variant on the sequence of (scene, seed) and scores it.
Its artefacts land in results/<suite>/<scene>/seed-<n>/<variant>/ (track.npz, metrics.json, job.json)
through a staging folder, so a job folder is either complete or absent. job.json records the status
(ok | failed), the error and timings; a rerun skips jobs whose job.json says ok, and retries the
rest. Sequences are generated once per (scene, seed) into a cache folder shared by every variant
(and every suite), and a sequence's track jobs start as soon as it is ready.

A job that raises is recorded as failed with its error and the other jobs complete. With Ray the
results folder and the sequence cache must be on a filesystem every node sees.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as dt
import enum
import json
import multiprocessing
import os
import socket
import sys
import time
import traceback
from dataclasses import dataclass
from importlib.metadata import version as package_version
from pathlib import Path
from typing import Any, Callable, Mapping

from simbench.atomic import staging_dir, write_json
from simbench.evaluation import METRICS_FILE, EvalConfig, evaluate, read_metrics, write_metrics
from simbench.suite import Job, SuiteSpec
from tracker.errors import InputError

SCHEMA_VERSION = 1
JOB_FILE, TRACK_FILE, SUITE_FILE = "job.json", "track.npz", "suite.json"
EXECUTORS = ("local", "ray")


class JobStatus(str, enum.Enum):
    """What job.json says of a job."""

    OK = "ok"
    FAILED = "failed"


class Outcome(str, enum.Enum):
    """What this run did with a job."""

    DONE = "done"
    FAILED = "failed"
    SKIPPED = "skipped"


def real_generate(scene: str, out_dir: Path, seed: int) -> None:
    """Generate the sequence of built-in `scene` and `seed` into `out_dir` (atomically)."""
    from simbench.generate import generate
    from simbench.scenes import load_scene
    generate(load_scene(scene), out_dir, seed, force=False, progress=False)


def real_track(seq_dir: Path, variant: str, out_path: Path, seed: int, overrides: Mapping) -> None:
    """Run tracker variant `variant` on the sequence folder, writing track.npz to `out_path`."""
    from simbench.track_output import track_to_file
    track_to_file(seq_dir, variant, out_path, seed=seed, overrides=dict(overrides) or None, progress=False)


@dataclass(frozen=True)
class JobFns:
    """The two steps a job runs; module-level functions so that they pickle to workers.

    generate(scene, out_dir, seed) writes a complete sequence folder at out_dir or nothing;
    track(seq_dir, variant, out_path, seed, overrides) writes track.npz at out_path.
    """

    generate: Callable[[str, Path, int], None] = real_generate
    track: Callable[[Path, str, Path, int, Mapping], None] = real_track


@dataclass(frozen=True)
class JobResult:
    """One finished job as reported to the caller. record: the job.json document."""

    job: Job
    outcome: Outcome
    record: Mapping[str, Any]


@dataclass(frozen=True)
class RunSummary:
    """A run of a suite: every job's result, in the suite's job order. root: results/<suite>/."""

    suite: str
    root: Path
    results: tuple[JobResult, ...]

    def count(self, outcome: Outcome) -> int:
        return sum(r.outcome is outcome for r in self.results)


@dataclass(frozen=True)
class _Task:
    """What a worker needs for one track job (plain, picklable values)."""

    suite: str
    job: Job
    job_dir: Path
    seq_dir: Path
    overrides: dict
    eval: EvalConfig
    fns: JobFns
    generate_s: float | None = None


@dataclass(frozen=True)
class SuiteRecord:
    """What suite.json at a results root says the suite declares (written by every `simbench run`)."""

    name: str
    scenes: tuple[str, ...]
    seeds: tuple[int, ...]
    variants: tuple[str, ...]


def write_suite_record(suite: SuiteSpec, root: Path) -> None:
    """results/<suite>/suite.json: the scenes, seeds and variants this run's suite declares."""
    write_json(Path(root) / SUITE_FILE, {
        "schema_version": SCHEMA_VERSION, "suite": suite.name, "suite_file": str(suite.path),
        "scenes": list(suite.scenes), "seeds": list(suite.seeds), "variants": list(suite.variants),
    })


def read_suite_record(root: str | Path) -> SuiteRecord | None:
    """The suite.json of results folder `root`; None if absent, InputError if it is not that document."""
    path = Path(root) / SUITE_FILE
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(path, "file", "a suite.json written by `simbench run` (it is unreadable)") from None

    def names(key: str) -> tuple[str, ...]:
        v = doc.get(key)
        if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise InputError(path, key, "a list of names, as `simbench run` writes it")
        return tuple(v)

    if not isinstance(doc, dict) or doc.get("schema_version") != SCHEMA_VERSION:
        raise InputError(path, "schema_version", f"{SCHEMA_VERSION} (a suite.json written by `simbench run`)")
    seeds = doc.get("seeds")
    if not (isinstance(seeds, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in seeds)):
        raise InputError(path, "seeds", "a list of integers, as `simbench run` writes it")
    return SuiteRecord(str(doc.get("suite")), names("scenes"), tuple(seeds), names("variants"))


def sequence_dir(sequences: Path, scene: str, seed: int) -> Path:
    """The cached sequence folder of (scene, seed)."""
    return Path(sequences) / scene / f"seed-{seed}"


def read_job(job_dir: Path) -> dict | None:
    """The job.json of `job_dir`, or None if it is absent or unreadable (the job is then unfinished)."""
    try:
        data = json.loads((Path(job_dir) / JOB_FILE).read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) else None


def is_finished(job_dir: Path) -> bool:
    """job.json says ok and the artefacts it lists are there."""
    rec = read_job(job_dir)
    return (rec is not None and rec.get("status") == JobStatus.OK.value
            and (Path(job_dir) / TRACK_FILE).is_file() and (Path(job_dir) / METRICS_FILE).is_file())


def _sequence_ready(seq_dir: Path) -> bool:
    return (seq_dir / "meta.json").is_file() and (seq_dir / "gt.npz").is_file()


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def _record(task: _Task, status: JobStatus, started: str, timings: dict, error: BaseException | None,
            tb: str | None = None) -> dict:
    return {
        "schema_version": SCHEMA_VERSION,
        "suite": task.suite,
        "scene": task.job.scene,
        "seed": task.job.seed,
        "variant": task.job.variant,
        "status": status.value,
        "error": None if error is None else f"{type(error).__name__}: {' '.join(str(error).split())}",
        "traceback": tb,
        "timings": {"generate_s": task.generate_s, **timings},
        "started_at": started,
        "finished_at": _now(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "sequence_dir": str(task.seq_dir.resolve()),
        "overrides": task.overrides,
        "simbench_version": package_version("simbench"),
    }


def write_failure(task: _Task, error: BaseException, started: str | None = None, tb: str | None = None) -> dict:
    """Replace the job folder with one holding only a failed job.json; returns the record."""
    rec = _record(task, JobStatus.FAILED, started or _now(), {}, error, tb)
    with staging_dir(task.job_dir, force=True) as tmp:
        write_json(tmp / JOB_FILE, rec)
    return rec


def run_job(task: _Task) -> dict:
    """Worker body: track, score, write the job folder atomically. Never raises on a job error."""
    started, t0 = _now(), time.perf_counter()
    try:
        with staging_dir(task.job_dir, force=True) as tmp:
            task.fns.track(task.seq_dir, task.job.variant, tmp / TRACK_FILE, task.job.seed, task.overrides)
            t1 = time.perf_counter()
            write_metrics(evaluate(task.seq_dir, tmp / TRACK_FILE, task.eval), tmp / METRICS_FILE)
            t2 = time.perf_counter()
            rec = _record(task, JobStatus.OK, started,
                          {"track_s": round(t1 - t0, 3), "eval_s": round(t2 - t1, 3), "total_s": round(t2 - t0, 3)},
                          None)
            write_json(tmp / JOB_FILE, rec)
        return rec
    except Exception as exc:  # a failing job is recorded, the suite goes on
        return write_failure(task, exc, started, traceback.format_exc())


def run_generate(fns: JobFns, scene: str, seq_dir: Path, seed: int) -> float:
    """Worker body: generate one sequence; returns the seconds it took."""
    t0 = time.perf_counter()
    fns.generate(scene, seq_dir, seed)
    if not _sequence_ready(seq_dir):
        raise RuntimeError(f"generation of {scene} seed {seed} left no complete sequence at {seq_dir}")
    return round(time.perf_counter() - t0, 3)


class _LocalPool:
    """concurrent.futures process pool (spawned workers: no inherited GL or thread state)."""

    def __init__(self, workers: int | None):
        self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
        self._pending: set[cf.Future] = set()

    def submit(self, fn, *args) -> cf.Future:
        fut = self._pool.submit(fn, *args)
        self._pending.add(fut)
        return fut

    def next_done(self) -> tuple[cf.Future, Any, BaseException | None]:
        done, _ = cf.wait(self._pending, return_when=cf.FIRST_COMPLETED)
        fut = next(iter(done))
        self._pending.discard(fut)
        exc = fut.exception()
        return fut, None if exc else fut.result(), exc

    def pending(self) -> bool:
        return bool(self._pending)

    def close(self, cancel: bool) -> None:
        self._pool.shutdown(wait=True, cancel_futures=cancel)


class _RayPool:
    """Ray tasks, one CPU each, on the cluster at `address` or on a local instance started here."""

    def __init__(self, workers: int | None, address: str | None):
        import ray
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started and address:
            ray.init(address=address, log_to_driver=False)
        elif self._started:
            # A local instance's workers see what this process sees, as spawned pool workers do.
            path = os.pathsep.join(p for p in sys.path if p)
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": {"PYTHONPATH": path}})
        self._remote = {}
        self._pending: list = []

    def submit(self, fn, *args):
        remote = self._remote.setdefault(fn, self._ray.remote(num_cpus=1, max_retries=0)(fn))
        ref = remote.remote(*args)
        self._pending.append(ref)
        return ref

    def next_done(self):
        (ref,), _ = self._ray.wait(self._pending, num_returns=1)
        self._pending.remove(ref)
        try:
            return ref, self._ray.get(ref), None
        except Exception as exc:  # RayTaskError wraps the worker's exception; crashes land here too
            return ref, None, getattr(exc, "cause", None) or exc

    def pending(self) -> bool:
        return bool(self._pending)

    def close(self, cancel: bool) -> None:
        if cancel:
            for ref in self._pending:
                self._ray.cancel(ref, force=True)
        if self._started:
            self._ray.shutdown()


def run_suite(suite: SuiteSpec, results: str | Path, *, sequences: str | Path = "runs/sequences",
              executor: str = "local", workers: int | None = None, address: str | None = None,
              fns: JobFns = JobFns(), on_result: Callable[[JobResult, int, int], None] | None = None
              ) -> RunSummary:
    """Run every unfinished job of `suite` into results/<suite.name>/; returns what happened to each.

    executor: 'local' (process pool of `workers`, default one per CPU) or 'ray' (`address` of a
    cluster to join, else a local instance with `workers` CPUs). on_result(result, n_finished,
    n_jobs) is called as each job finishes (skipped jobs first).
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    root = Path(results) / suite.name
    sequences = Path(sequences)
    jobs = suite.jobs()
    out: dict[Job, JobResult] = {}
    write_suite_record(suite, root)

    def report(res: JobResult) -> None:
        out[res.job] = res
        if on_result is not None:
            on_result(res, len(out), len(jobs))

    def task(job: Job, generate_s: float | None = None) -> _Task:
        return _Task(suite.name, job, root / job.key, sequence_dir(sequences, job.scene, job.seed),
                     dict(suite.overrides.get(job.variant, {})), suite.eval, fns, generate_s)

    todo: dict[tuple[str, int], list[Job]] = {}
    for job in jobs:
        if is_finished(root / job.key):
            report(JobResult(job, Outcome.SKIPPED, read_job(root / job.key)))
        else:
            todo.setdefault((job.scene, job.seed), []).append(job)

    pool = _LocalPool(workers) if executor == "local" else _RayPool(workers, address)
    handles: dict[Any, tuple[str, Any]] = {}
    interrupted = True
    try:
        for (scene, seed), pair_jobs in todo.items():
            seq = sequence_dir(sequences, scene, seed)
            if _sequence_ready(seq):
                for job in pair_jobs:
                    handles[pool.submit(run_job, task(job))] = ("track", job)
            else:
                handles[pool.submit(run_generate, fns, scene, seq, seed)] = ("generate", (scene, seed))
        while pool.pending():
            handle, value, exc = pool.next_done()
            kind, what = handles.pop(handle)
            if kind == "generate":
                for job in todo[what]:
                    if exc is None:
                        handles[pool.submit(run_job, task(job, value))] = ("track", job)
                    else:
                        report(JobResult(job, Outcome.FAILED, write_failure(task(job), exc)))
            elif exc is None:
                ok = value["status"] == JobStatus.OK.value
                report(JobResult(what, Outcome.DONE if ok else Outcome.FAILED, value))
            else:  # the worker itself died (or Ray lost it): record that against the job
                report(JobResult(what, Outcome.FAILED, write_failure(task(what), exc)))
        interrupted = False
    finally:
        pool.close(cancel=interrupted)
    return RunSummary(suite.name, root, tuple(out[j] for j in jobs))


@dataclass(frozen=True)
class ResultRow:
    """One job folder of a results tree. metrics: metrics.json's scalars ({} unless status is ok)."""

    scene: str
    seed: int
    variant: str
    status: JobStatus
    error: str | None
    metrics: Mapping[str, Any]
    job_dir: Path
    record: Mapping[str, Any]


def load_results(root: str | Path) -> tuple[ResultRow, ...]:
    """Every job of the results folder `root` (results/<suite>/), sorted by (scene, variant, seed).

    Hidden folders (a job's `.NAME.*.partial` staging folder, copies of one) are skipped.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "results folder", "an existing folder written by `simbench run`")
    rows = []
    for path in root.glob(f"*/seed-*/*/{JOB_FILE}"):
        if any(part.startswith(".") for part in path.relative_to(root).parts):
            continue  # staging (.partial) and other hidden folders are never results
        rec = read_job(path.parent)
        if rec is None:
            raise InputError(path, "file", "a job.json written by `simbench run` (it is unreadable)")
        try:
            status = JobStatus(rec.get("status"))
            key = (str(rec["scene"]), int(rec["seed"]), str(rec["variant"]))
        except (KeyError, TypeError, ValueError):
            raise InputError(path, "status/scene/seed/variant", "the fields `simbench run` writes") from None
        metrics: Mapping[str, Any] = {}
        if status is JobStatus.OK:
            metrics = read_metrics(path.parent / METRICS_FILE)["metrics"]
        rows.append(ResultRow(*key, status, rec.get("error"), metrics, path.parent, rec))
    return tuple(sorted(rows, key=lambda r: (r.scene, r.variant, r.seed)))
