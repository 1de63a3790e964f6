"""Run a suite's jobs on a local process pool or a Ray cluster, resumably.

Each job (scene, seed, variant) tracks one variant on the sequence of (scene, seed) and scores it.
Its artefacts land in results/<suite>/<scene>/seed-<n>/<variant>/ (simbench.layout: track.npz, metrics.json, job.json)
through a staging folder, so a job folder is either complete or absent. job.json records the status
(ok | failed), the error and timings; a rerun skips jobs whose job.json says ok, and retries the
rest. Sequences are generated once per (scene, seed) into a cache folder shared by every variant
(and every suite), and a sequence's track jobs start as soon as it is ready.

A job that raises is recorded as failed with its error and the other jobs complete. A worker
process that dies (killed, out of memory) fails only the job it was running: that job is retried
once in a fresh worker, then recorded failed. A complete job folder is never overwritten. Workers
exit when the run's process dies (Linux: PR_SET_PDEATHSIG, elsewhere a parent-pid watch).

A run holds an exclusive lock on results/<suite>/ (the `.lock` file, flock: released by the kernel
when the holder dies, so a stale lock of a dead pid is simply taken over); a second run on it is an
InputError naming the holder's pid. Holding the lock, a run removes the hidden staging leftovers
(`.*.partial`, `.*.old`, `.*.tmp`) a killed run left in its job folders; every reader of results
ignores hidden folders.

A cached sequence carries cache.json: the scene, the seed, the sha256 of the resolved scene spec and
the generator (simbench) version. A sequence whose cache.json or meta.json does not match what the
job asks for is moved aside and regenerated, never reused.

With Ray the results folder and the sequence cache must be on a filesystem every node sees.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import datetime as dt
import enum
import json
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from importlib.metadata import version as package_version
from pathlib import Path
from typing import Any, Callable, Mapping

from simbench.atomic import staging_dir, write_json
from simbench.evaluation.evaluation import METRICS_FILE, EvalConfig, evaluate, read_metrics, write_metrics
from simbench.layout import job_files, sequence_dir, sequence_ready, staging_levels
from simbench.generation.spec_hash import real_scene_hash
from simbench.suite import Job, SuiteSpec
from tracker.errors import InputError
from tracker.sequence_input import META_FILE

SCHEMA_VERSION = 1
JOB_FILE, TRACK_FILE, SUITE_FILE = "job.json", "track.npz", "suite.json"
LOCK_FILE, CACHE_FILE = ".lock", "cache.json"
CACHE_SCHEMA_VERSION = 1
# A worker death is retried this many times in a fresh worker before the job is recorded failed.
WORKER_RETRIES = 1
EXECUTORS = ("local", "ray")


class JobStatus(str, enum.Enum):
    """What job.json says of a job."""

    OK = "ok"
    FAILED = "failed"


class Outcome(enum.StrEnum):
    """What this run did with a job (or a claims study with a flip trial); prints as its value."""

    DONE = "done"
    FAILED = "failed"
    SKIPPED = "skipped"


def real_generate(scene: str, out_dir: Path, seed: int) -> None:
    """Generate the sequence of `scene` (a built-in name or a scene file) and `seed` into `out_dir`
    (atomically)."""
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene
    generate(load_scene(scene), out_dir, seed, force=False, progress=False)


def real_track(seq_dir: Path, variant: str, out_path: Path, seed: int, overrides: Mapping) -> None:
    """Run tracker variant `variant` on the sequence folder, writing track.npz to `out_path`."""
    from simbench.track_output import track_to_file
    track_to_file(seq_dir, variant, out_path, seed=seed, overrides=dict(overrides) or None, progress=False)


@dataclass(frozen=True)
class JobFns:
    """The steps a job runs; module-level functions so that they pickle to workers.

    generate(scene, out_dir, seed) writes a complete sequence folder at out_dir or nothing;
    track(seq_dir, variant, out_path, seed, overrides) writes track.npz at out_path;
    scene_hash(scene) names the scene spec's content (the sequence cache's key, with the seed).
    """

    generate: Callable[[str, Path, int], None] = real_generate
    track: Callable[[Path, str, Path, int, Mapping], None] = real_track
    scene_hash: Callable[[str], str] = real_scene_hash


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
    attempt: int = 1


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


def error_line(error: BaseException) -> str:
    """A job's error as job.json records it: its type and its message on one line."""
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def _record(task: _Task, status: JobStatus, started: str, timings: dict, error: BaseException | None,
            tb: str | None = None) -> dict:
    return {
        "schema_version": SCHEMA_VERSION,
        "suite": task.suite,
        "scene": task.job.scene,
        "scene_key": task.job.scene_key,
        "scene_file": task.job.source or None,
        "seed": task.job.seed,
        "variant": task.job.variant,
        "status": status.value,
        "error": None if error is None else error_line(error),
        "traceback": tb,
        "timings": {"generate_s": task.generate_s, **timings},
        "started_at": started,
        "finished_at": _now(),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "sequence_dir": str(task.seq_dir.resolve()),
        "overrides": task.overrides,
        "attempt": task.attempt,
        "simbench_version": package_version("simbench"),
    }


def write_failure(task: _Task, error: BaseException, started: str | None = None, tb: str | None = None) -> dict:
    """Replace the job folder with one holding only a failed job.json; returns the record.

    A complete (finished) job folder is never replaced: its own record is returned instead.
    """
    if is_finished(task.job_dir):
        return read_job(task.job_dir)
    rec = _record(task, JobStatus.FAILED, started or _now(), {}, error, tb)
    with staging_dir(task.job_dir, force=True) as tmp:
        write_json(tmp / JOB_FILE, rec)
    return rec


def run_job(task: _Task) -> dict:
    """Worker body: track, score, write the job folder atomically. Never raises on a job error."""
    started, t0 = _now(), time.perf_counter()
    if is_finished(task.job_dir):  # finished meanwhile: a complete job folder is never overwritten
        return read_job(task.job_dir)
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


def cache_record(fns: JobFns, scene: str, seed: int, name: str | None = None) -> dict:
    """What a cached sequence of (scene, seed) must carry in cache.json to be reused; `scene` is
    what loads it (a built-in name or a scene file), `name` the scene's name (default `scene`)."""
    return {"schema_version": CACHE_SCHEMA_VERSION, "scene": name or scene, "seed": seed,
            "scene_spec_sha256": fns.scene_hash(scene), "generator_version": package_version("simbench")}


def cache_matches(seq_dir: Path, record: Mapping) -> bool:
    """The sequence at `seq_dir` is complete, its cache.json is `record` and its meta.json names
    the same scene and seed (a folder copied under another seed's name does not match)."""
    if not sequence_ready(seq_dir):
        return False
    try:
        cached = json.loads((seq_dir / CACHE_FILE).read_text(encoding="utf-8"))
        meta = json.loads((seq_dir / META_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (cached == dict(record) and isinstance(meta, dict)
            and meta.get("scene") == record["scene"] and meta.get("seed") == record["seed"])


def _discard(path: Path) -> None:
    """Remove a folder: first renamed to a hidden name (readers skip it), then deleted."""
    if not path.exists():
        return
    aside = path.with_name(f".{path.name}.{os.getpid()}.stale")
    os.replace(path, aside)
    shutil.rmtree(aside, ignore_errors=True)


def run_generate(fns: JobFns, scene: str, seq_dir: Path, seed: int, record: Mapping | None = None) -> float:
    """Worker body: generate one sequence (and its cache.json record); returns the seconds it took."""
    t0 = time.perf_counter()
    fns.generate(scene, seq_dir, seed)
    if not sequence_ready(seq_dir):
        raise RuntimeError(f"generation of {scene} seed {seed} left no complete sequence at {seq_dir}")
    if record is not None:
        write_json(seq_dir / CACHE_FILE, dict(record))
    return round(time.perf_counter() - t0, 3)


class WorkerDied(RuntimeError):
    """The worker process running a task died before returning (killed, crashed)."""


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker exit when the process that started it dies."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(70)
            time.sleep(0.5)

    if os.getppid() != parent_pid:  # the parent died before the death signal was armed
        os._exit(70)
    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _worker_main(conn, parent_pid: int) -> None:
    """A local pool worker: run (task id, fn, args) messages until None or the pipe closes."""
    _die_with_parent(parent_pid)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        tid, fn, args = msg
        try:
            reply = (tid, True, fn(*args))
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which decides
            reply = (tid, False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception
            conn.send((tid, False, RuntimeError(f"{type(exc).__name__}: {exc} (sending {type(reply[2]).__name__})")))


@dataclass
class _Worker:
    proc: Any
    conn: Any
    task: int | None = None


class LocalPool:
    """Spawned worker processes (no inherited GL or thread state), one task at a time each.

    Unlike a concurrent.futures pool, a worker's death fails only the task it was running
    (reported as WorkerDied); the next task starts in a fresh worker.
    """

    def __init__(self, workers: int | None):
        self._n = workers or os.cpu_count() or 1
        self._ctx = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []
        self._queue: collections.deque = collections.deque()
        self._ids = 0

    def _start(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True,
                                 name=f"simbench-worker-{len(self._workers)}")
        proc.start()
        child.close()
        w = _Worker(proc, parent)
        self._workers.append(w)
        return w

    def _dispatch(self) -> None:
        while self._queue:
            idle = next((w for w in self._workers if w.task is None), None)
            if idle is None:
                if len(self._workers) >= self._n:
                    return
                idle = self._start()
            tid, fn, args = self._queue.popleft()
            idle.task = tid
            try:
                idle.conn.send((tid, fn, args))
            except (OSError, EOFError):  # it died while idle: next_done reports it against this task
                pass

    def submit(self, fn, *args) -> int:
        self._ids += 1
        self._queue.append((self._ids, fn, args))
        self._dispatch()
        return self._ids

    def _retire(self, w: _Worker) -> None:
        self._workers.remove(w)
        with contextlib.suppress(Exception):
            w.conn.close()
        w.proc.join(timeout=5)

    def next_done(self) -> tuple[int, Any, BaseException | None]:
        while True:
            busy = [w for w in self._workers if w.task is not None]
            ready = multiprocessing.connection.wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                tid, closed = w.task, False
                try:
                    if w.conn.poll():
                        got, ok, value = w.conn.recv()
                        w.task = None
                        self._dispatch()
                        return got, (value if ok else None), (None if ok else value)
                except (EOFError, OSError):
                    closed = True
                if not closed and w.proc.sentinel not in ready:
                    continue
                # The worker is gone without an answer: only its own task fails.
                self._retire(w)
                code = w.proc.exitcode
                how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                self._dispatch()
                return tid, None, WorkerDied(f"worker process {w.proc.pid} died ({how}) while running the job")

    def pending(self) -> bool:
        return bool(self._queue) or any(w.task is not None for w in self._workers)

    def close(self, cancel: bool) -> None:
        self._queue.clear()
        for w in self._workers:
            if w.task is None:
                with contextlib.suppress(Exception):
                    w.conn.send(None)
            elif cancel:
                w.proc.kill()
        for w in list(self._workers):
            w.proc.join(timeout=None if not cancel else 10)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            self._retire(w)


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


def _holder(path: Path) -> str:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return f"pid {doc['pid']} on {doc['host']} (since {doc['started_at']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process whose pid it does not record"


@contextlib.contextmanager
def results_lock(root: Path):
    """Hold the exclusive lock of results folder `root` for the block (InputError if another holds it).

    flock on root/.lock: the kernel drops it when the holder dies, so a lock file naming a dead pid
    is taken over. The file is never deleted (deleting it would let two runs hold two inodes).
    """
    import fcntl
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(root, "lock", f"held by `simbench run` {_holder(path)}: one run at a time "
                                           "on a results folder; wait for it to finish") from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "started_at": _now()}).encode())
        yield path
    finally:
        os.close(fd)


def sweep_staging(root: Path) -> list[Path]:
    """Remove the hidden staging leftovers of killed runs in results folder `root` (call it holding
    the lock): .*.partial / .*.old / .*.stale folders and .*.tmp files; returns what was removed."""
    removed = []
    for level in staging_levels():
        for pattern in (".*.partial", ".*.old", ".*.stale", ".*.tmp"):
            for path in root.glob(level + pattern):
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                removed.append(path)
    return removed


def run_suite(suite: SuiteSpec, results: str | Path, *, sequences: str | Path = "runs/sequences",
              executor: str = "local", workers: int | None = None, address: str | None = None,
              fns: JobFns = JobFns(), on_result: Callable[[JobResult, int, int], None] | None = None
              ) -> RunSummary:
    """Run every unfinished job of `suite` into results/<suite.name>/; returns what happened to each.

    executor: 'local' (process pool of `workers`, default one per CPU) or 'ray' (`address` of a
    cluster to join, else a local instance with `workers` CPUs). on_result(result, n_finished,
    n_jobs) is called as each job finishes (skipped jobs first). InputError (nothing run) if
    another run holds the results folder's lock.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    root = Path(results) / suite.name
    with results_lock(root):
        sweep_staging(root)
        return _run_locked(suite, root, Path(sequences), executor, workers, address, fns, on_result)


def _run_locked(suite: SuiteSpec, root: Path, sequences: Path, executor: str, workers: int | None,
                address: str | None, fns: JobFns, on_result) -> RunSummary:
    jobs = suite.jobs()
    out: dict[Job, JobResult] = {}
    write_suite_record(suite, root)

    def report(res: JobResult) -> None:
        out[res.job] = res
        if on_result is not None:
            on_result(res, len(out), len(jobs))

    def task(job: Job, generate_s: float | None = None) -> _Task:
        return _Task(suite.name, job, root / job.key, sequence_dir(sequences, job.scene_key, job.seed),
                     dict(suite.overrides.get(job.variant, {})), suite.eval, fns, generate_s)

    def failed(t: _Task, exc: BaseException) -> None:
        rec = write_failure(t, exc)
        ok = rec.get("status") == JobStatus.OK.value  # finished meanwhile: never overwritten
        report(JobResult(t.job, Outcome.DONE if ok else Outcome.FAILED, rec))

    todo: dict[tuple[str, int], list[Job]] = {}
    for job in jobs:
        if is_finished(root / job.key):
            report(JobResult(job, Outcome.SKIPPED, read_job(root / job.key)))
        else:
            todo.setdefault((job.scene_ref, job.seed), []).append(job)

    pool = LocalPool(workers) if executor == "local" else _RayPool(workers, address)
    handles: dict[Any, tuple[str, Any]] = {}
    interrupted = True
    try:
        for (scene, seed), pair_jobs in todo.items():
            seq = sequence_dir(sequences, pair_jobs[0].scene_key, seed)
            record = cache_record(fns, scene, seed, pair_jobs[0].scene)
            if cache_matches(seq, record):
                for job in pair_jobs:
                    handles[pool.submit(run_job, task(job))] = ("track", task(job))
            else:
                _discard(seq)  # absent, incomplete or made from another spec / seed / version
                args = (fns, scene, seq, seed, record)
                handles[pool.submit(run_generate, *args)] = ("generate", (args, 1))
        while pool.pending():
            handle, value, exc = pool.next_done()
            kind, what = handles.pop(handle)
            if kind == "generate":
                args, attempt = what
                if isinstance(exc, WorkerDied) and attempt <= WORKER_RETRIES:
                    _discard(args[2])
                    handles[pool.submit(run_generate, *args)] = ("generate", (args, attempt + 1))
                    continue
                for job in todo[(args[1], args[3])]:
                    if exc is None:
                        t = task(job, value)
                        handles[pool.submit(run_job, t)] = ("track", t)
                    else:
                        failed(task(job), exc)
            elif exc is None:
                ok = value["status"] == JobStatus.OK.value
                report(JobResult(what.job, Outcome.DONE if ok else Outcome.FAILED, value))
            elif what.attempt <= WORKER_RETRIES:  # the worker died (or Ray lost it): once more, afresh
                again = dataclasses.replace(what, attempt=what.attempt + 1)
                handles[pool.submit(run_job, again)] = ("track", again)
            else:
                failed(what, exc)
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
    for path in job_files(root, JOB_FILE):  # staging (.partial) and other hidden folders are never results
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
