"""`simbench run SUITE`: run a suite's jobs on a local process pool or a Ray cluster, resumably."""

from __future__ import annotations

import argparse
import importlib.util
import sys

from tracker.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a benchmark suite (local process pool or Ray)",
                       description="Run every unfinished job of a suite into RESULTS/<suite>/. "
                                   "Finished jobs are skipped; failed jobs are retried. One run at a "
                                   "time per results folder (a second exits 2 naming the holder's pid).")
    p.add_argument("suite", help="built-in suite name (ci, demo, paper, paper-core) or suite TOML file")
    p.add_argument("--results", default="results", help="results root (default: results)")
    p.add_argument("--sequences", default="runs/sequences",
                   help="cache of generated sequences, shared by suites (default: runs/sequences)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=int, default=None, help="parallel jobs (default: one per CPU)")
    p.add_argument("--address", default=None,
                   help="Ray cluster address to join (implies --executor ray); default: a local Ray instance")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.runner import Outcome, run_suite
    from simbench.data import resolve
    from simbench.suite import load_suite

    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", "workers", "a positive integer")
    executor = "ray" if args.address else args.executor
    if executor == "ray" and importlib.util.find_spec("ray") is None:
        raise InputError("--executor", "ray", "needs Ray installed: pip install 'simbench[ray]'")
    suite = load_suite(resolve("suites", args.suite, "suite"))

    def progress(res, n, total):
        rec = res.record
        took = (rec.get("timings") or {}).get("total_s")
        tail = f" {took:.1f} s" if isinstance(took, (int, float)) else ""
        err = f": {rec.get('error')}" if res.outcome is Outcome.FAILED else ""
        print(f"[{n}/{total}] {res.job.key} {res.outcome.value}{tail}{err}", file=sys.stderr, flush=True)

    summary = run_suite(suite, args.results, sequences=args.sequences, executor=executor,
                        workers=args.workers, address=args.address, on_result=progress)
    print(f"{suite.name}: {summary.count(Outcome.DONE)} done, {summary.count(Outcome.SKIPPED)} skipped, "
          f"{summary.count(Outcome.FAILED)} failed -> {summary.root}")
    return 1 if summary.count(Outcome.FAILED) else 0
