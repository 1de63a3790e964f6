"""`simbench eval SEQ_DIR TRACK`: score one track.npz against its sequence, write metrics.json."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="score a track.npz against a sequence's ground truth",
                       description="Score TRACK (track.npz) against the ground truth of SEQ_DIR and "
                                   "write metrics.json (default: beside the track).")
    p.add_argument("seq_dir", help="sequence folder made by `simbench generate`")
    p.add_argument("track", help="track.npz written by `simbench track`")
    p.add_argument("--json", dest="out", metavar="OUT_JSON", default=None,
                   help="metrics.json path (default: TRACK's folder/metrics.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.evaluation import METRICS_FILE, evaluate, write_metrics

    result = evaluate(args.seq_dir, args.track)
    out = write_metrics(result, args.out or Path(args.track).with_name(METRICS_FILE))
    for name, value in result.metrics.items():
        shown = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
        print(f"{name:28s} {shown}")
    print(f"wrote {out}")
    return 0
