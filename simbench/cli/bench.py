"""`simbench bench TARGET`: run a benchmark, print its table and write it under ./results/."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from simbench.benchmarks import TARGETS

    p = sub.add_parser("bench", help="speed benchmarks (medians and ratios)",
                       description="Run benchmark TARGET, print its Markdown table and write it to the "
                                   "target's results file (or --out).")
    p.add_argument("target", choices=sorted(TARGETS), help="what to measure")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats; medians are reported (default 3)")
    p.add_argument("--out", default=None, help="where to write the table (default: the target's results file under ./results/)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.atomic import write_bytes
    from simbench.benchmarks import load_target
    from tracker.errors import InputError

    if args.repeats < 1:
        raise InputError("--repeats", "--repeats", f"a positive integer, got {args.repeats}")
    target = load_target(args.target)
    print(f"bench {args.target}: {target.DESCRIPTION}", flush=True)
    report = target.run(args.repeats)
    print(report)
    # Relative to the working directory: never into the installed package's folder.
    out = Path(args.out) if args.out else Path(target.RESULTS_FILE)
    write_bytes(out, report.encode("utf-8"))
    print(f"wrote {out}")
    return 0
