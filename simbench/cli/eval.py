"""`simbench eval SEQ_DIR TRACK`: score one track.npz against its sequence, write metrics.json.

Bad input (a track that is not a float NPZ of the contract's shapes, a gt.npz with non-finite
values, an --json path that cannot be a file) is one line on stderr and exit 2, nothing written.
Frames with no prediction are counted (missing_frames) and scored as lost (simbench.evaluation.metrics).
"""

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
    from simbench.cli import check_output_file
    from simbench.evaluation.evaluation import METRICS_FILE, evaluate, write_metrics

    out = check_output_file(args.out or Path(args.track).with_name(METRICS_FILE), "--json")
    result = evaluate(args.seq_dir, args.track)
    out = write_metrics(result, out)
    for name, value in result.metrics.items():
        shown = "-" if value is None else (f"{value:.4g}" if isinstance(value, float) else str(value))
        print(f"{name:28s} {shown}")
    print(f"wrote {out}")
    return 0
