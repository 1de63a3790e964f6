"""`simbench generate SCENE --out DIR --seed N [--force]`: write one synthetic sequence folder."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="render a scene into a sequence folder with ground truth",
                       description="Generate the sequence folder DIR (frames/, meta.json, init.json, gt.npz) "
                                   "for SCENE, a built-in scene name (see `simbench list`) or a .toml path.")
    p.add_argument("scene", help="built-in scene name or path to a scene .toml")
    p.add_argument("--out", required=True, help="sequence folder to create")
    p.add_argument("--seed", type=int, required=True, help="seed (non-negative integer): same seed, same sequence")
    p.add_argument("--force", action="store_true", help="replace DIR if it exists (only once the new one is complete)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.generate import generate
    from simbench.scenes import load_scene
    from tracker.errors import InputError

    if args.seed < 0:
        raise InputError("--seed", "--seed", f"a non-negative integer, got {args.seed}")
    out = generate(load_scene(args.scene), args.out, args.seed, force=args.force, progress=not args.quiet)
    print(f"wrote {out}")
    return 0
