"""`simbench export SEQ_DIR [--track TRACK] --format F --out FILE`: standard formats out."""

from __future__ import annotations

import argparse

from simbench.formats.export_formats import FORMATS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write ground truth or a track as H36M-17 / VideoPose3D / COCO / BVH",
                       description="Export the ground truth of SEQ_DIR (gt.npz), or a track on it (--track; no "
                                   "gt.npz needed), to a format other tools read: h36m17 (NPZ, mm), videopose3d "
                                   "(NPZ, VideoPose3D's positions_3d / positions_2d by subject and action), "
                                   "coco (keypoints JSON), bvh (joint angles).")
    p.add_argument("seq_dir", help="sequence folder")
    p.add_argument("--track", default=None, help="track.npz to export instead of the ground truth")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--subject", default="S1", help="videopose3d: the subject key (default S1)")
    p.add_argument("--action", default=None, help="videopose3d: the action key (default: the folder's name)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.cli import check_output_file
    from simbench.formats.export import export

    out = check_output_file(args.out, "--out")
    out = export(args.seq_dir, out, args.format, args.track, subject=args.subject, action=args.action)
    print(f"wrote {out}")
    return 0
