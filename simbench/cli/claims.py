"""`simbench claims`: run the paper suite and the trials its claims need, then write paper-claims.md."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from tracker.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("claims", help="reproduce the paper's claims -> RESULTS/paper-claims.md",
                       description="Run SUITE's unfinished jobs (resumably), the flip-injection trials and the "
                                   "interpenetration measurements the claims need, then decide each claim of "
                                   "the paper and write RESULTS/paper-claims.md.")
    p.add_argument("--suite", default="paper",
                   help="built-in suite name or suite TOML file (default: paper, the built-in paper suite)")
    p.add_argument("--results", default="results", help="results root (default: results)")
    p.add_argument("--sequences", default="runs/sequences",
                   help="cache of generated sequences, shared by suites (default: runs/sequences)")
    p.add_argument("--workers", type=int, default=None, help="parallel jobs (default: one per CPU)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where the suite's jobs run (the flip trials use a local pool)")
    p.add_argument("--address", default=None, help="Ray cluster address to join (implies --executor ray)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: decide the claims from the results already there and write the report")
    p.set_defaults(func=run)


def _log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from simbench.studies.claims import CLAIMS, evaluate_claims
    from simbench.studies.claims_results import load_study
    from simbench.studies.claims_report import REPORT_FILE, write_claims_report
    from simbench.studies.claims_study import flip_jobs, measure_penetrations, run_flip_trials
    from simbench.runner import Outcome, run_suite
    from simbench.data import resolve
    from simbench.suite import load_suite

    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", "workers", "a positive integer")
    executor = "ray" if args.address else args.executor
    if executor == "ray" and not args.report_only and importlib.util.find_spec("ray") is None:
        raise InputError("--executor", "ray", "needs Ray installed: pip install 'simbench[ray]'")
    suite = load_suite(resolve("suites", args.suite, "--suite"))
    root = Path(args.results) / suite.name
    failures = 0
    if not args.report_only:
        def on_job(res, n, total):
            err = f": {res.record.get('error')}" if res.outcome is Outcome.FAILED else ""
            _log(f"[{n}/{total}] {res.job.key} {res.outcome.value}{err}")

        summary = run_suite(suite, args.results, sequences=args.sequences, executor=executor,
                            workers=args.workers, address=args.address, on_result=on_job)
        failures += summary.count(Outcome.FAILED)

        def on_flip(r, n, total):
            _log(f"[flip {n}/{total}] {r.job.scene}/seed-{r.job.seed}/{r.job.variant} {r.outcome}"
                 + (f": {r.error}" if r.error else ""))

        flips = run_flip_trials(flip_jobs(suite, root, Path(args.sequences)), workers=args.workers, on_result=on_flip)
        failures += sum(r.outcome == "failed" for r in flips)
    pen = measure_penetrations(root, suite.eval)
    _log(f"interpenetration: {pen.measured} measured, {pen.cached} cached, {len(pen.skipped)} not measurable")
    study = load_study(root, suite.eval.recover_window)
    verdicts = evaluate_claims(study)
    path = write_claims_report(Path(args.results) / REPORT_FILE, study, verdicts, CLAIMS, suite)
    for claim, v in zip(CLAIMS, verdicts):
        print(f"{claim.id}: {v.status.value} ({v.reason})")
    print(f"wrote {path}")
    return 1 if failures else 0
