"""`simbench gate RESULTS_DIR --gates gates.toml`: exit 1 when a gated metric is past its threshold,
undefined (null / NaN), from a failed job, or from fewer seeds than the suite (suite.json) declares."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gate", help="check a results folder against accuracy gates (exit 1 on failure)",
                       description="Check the jobs of RESULTS_DIR (results/<suite>/) against the thresholds "
                                   "of a gates file. Prints the failing rows and exits 1; exits 0 if all pass.")
    p.add_argument("results_dir", help="results/<suite>/ folder written by `simbench run`")
    p.add_argument("--gates", required=True, help="built-in gates name (e.g. ci) or gates TOML file")
    p.add_argument("--all", action="store_true", help="print passing checks too")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.data import resolve
    from simbench.studies.gate import check_gates, format_check, load_gates
    from simbench.runner import load_results, read_suite_record

    rules = load_gates(resolve("gates", args.gates, "--gates"))
    rows = load_results(args.results_dir)
    checks = check_gates(rules, rows, read_suite_record(args.results_dir))
    failing = [c for c in checks if not c.passed]
    for c in checks:
        if args.all or not c.passed:
            print(format_check(c))
    print(f"gate: {len(checks) - len(failing)}/{len(checks)} checks pass ({args.gates} on {args.results_dir})")
    return 1 if failing else 0
