"""`simbench generate SCENE --out DIR --seed N [--force]`: write one synthetic sequence folder."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help="render a scene into a sequence folder with ground truth",
                       description="Generate the sequence folder DIR (frames/, meta.json, init.json, gt.npz) "
                                   "for SCENE, a built-in scene name (see `simbench list`) or a .toml path.")
    p.add_argument("scene", help="built-in scene name or path to a scene .toml")
    p.add_argument("--out", required=True, help="sequence folder to create")
    p.add_argument("--seed", type=int, required=True, help="seed (non-negative integer): same seed, same sequence")
    p.add_argument("--force", action="store_true",
                   help="replace DIR if it is a sequence folder (has meta.json), only once the new one is complete")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.cli import check_output_file
    from simbench.generation.generate import generate
    from simbench.generation.scenes import load_scene
    from tracker.errors import InputError
    from tracker.sequence_input import META_FILE, MIN_FRAMES

    if args.seed < 0:
        raise InputError("--seed", "--seed", f"a non-negative integer, got {args.seed}")
    out = Path(args.out)
    if out.is_dir():
        if not args.force:
            raise InputError(out, "--out", "a folder that does not exist yet (pass --force to replace it)")
        if not (out / META_FILE).is_file():
            raise InputError(out, "--out", f"with --force, a sequence folder (one with {META_FILE}); "
                                                "this folder is not one, so it is left alone")
    elif out.exists() or out.is_symlink():
        raise InputError(out, "--out", "a sequence folder path; it is a file, left alone")
    else:
        check_output_file(out, "--out")  # its parent must be a folder (or not exist yet)
    scene = load_scene(args.scene)
    if scene.sequence.num_frames < MIN_FRAMES:
        raise InputError(scene.source or args.scene, "sequence.duration_s",
                         f"at least {MIN_FRAMES} frames (duration_s * fps >= {MIN_FRAMES - 0.5:g}), "
                         f"got {scene.sequence.num_frames}")
    for i, m in enumerate(scene.motion):
        if m.name == "bvh":   # a motion capture clip: say how much of it the joint limits cut
            from simbench.generation.motions.bvh_source import clamp_summary
            print(f"motion[{i}] bvh {clamp_summary(m.params, scene.subject.model)}")
    out = generate(scene, out, args.seed, force=args.force, progress=not args.quiet)
    print(f"wrote {out}")
    return 0
