"""`simbench report RESULTS_DIR`: summary tables (CSV, Markdown) and plots of a results folder."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="summary tables and plots of a results folder",
                       description="Write summary.csv, summary.md and plots/ for RESULTS_DIR "
                                   "(results/<suite>/), by default inside it.")
    p.add_argument("results_dir", help="results/<suite>/ folder written by `simbench run`")
    p.add_argument("--out", default=None, help="output folder (default: RESULTS_DIR)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.studies.report import write_report

    files = write_report(args.results_dir, args.out)
    for path in (files.summary_csv, files.summary_md, *files.plots):
        print(f"wrote {path}")
    for reason in files.skipped:
        print(f"skipped {reason}")
    return 0
