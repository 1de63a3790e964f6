"""`simbench track SEQ_DIR --variant NAME [--config override.toml] [--seed N] --out track.npz`."""

from __future__ import annotations

import argparse

from simbench.oracle import ORACLE_KINDS, oracle_name


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="run a tracker variant on a sequence folder, write track.npz",
                       description="Track the frames of SEQ_DIR (frames, meta.json's camera and init.json; "
                                   "never gt.npz) with a tracker variant and write track.npz atomically.")
    p.add_argument("seq_dir", help="sequence folder made by `simbench generate` (or your own footage)")
    p.add_argument("--variant", default="css", help="tracker variant (see `simbench variants`; default css)")
    p.add_argument("--config", default=None, metavar="TOML",
                   help="overrides: the variant's tables ([search], [objective], [dynamics], [budget])")
    p.add_argument("--seed", type=int, default=0, help="run seed (the tracker's random stream; default 0)")
    p.add_argument("--out", required=True, help="output track.npz path")
    p.add_argument("--oracle", action="append", choices=ORACLE_KINDS, default=[],
                   help="diagnostic run: feed the tracker this ground truth instead of what it measures or fits "
                        "(flow: the true image motion, flow term only; edges: boundaries of the true part maps; "
                        "model: the body model of the subject's true proportions); "
                        "repeatable; recorded in track.npz and labelled '+oracle-...' in its variant name")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.cli import check_output_file
    from simbench.track_output import track_to_file
    from tracker.errors import InputError
    from tracker.variants import read_toml

    if args.seed < 0:
        raise InputError("--seed", "seed", f"a non-negative integer, got {args.seed}")
    check_output_file(args.out, "--out")  # before tracking, not after the whole sequence
    overrides = read_toml(args.config) if args.config else None
    variant = oracle_name(args.variant, tuple(dict.fromkeys(args.oracle)))
    out = track_to_file(args.seq_dir, variant, args.out, seed=args.seed, overrides=overrides,
                        progress=not args.no_progress,
                        overrides_source=args.config or "overrides")
    print(f"wrote {out}")
    return 0
