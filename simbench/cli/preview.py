"""`simbench preview DIR`: a contact sheet and an MP4 of a sequence with its ground-truth skeleton."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("preview", help="contact sheet PNG and MP4 with the ground-truth skeleton drawn",
                       description="Write DIR/preview/contact_sheet.png and DIR/preview/preview.mp4: the frames "
                                   "of the sequence folder DIR with the ground-truth skeleton (meta.json's limbs).")
    p.add_argument("seq_dir", help="sequence folder made by `simbench generate`")
    p.add_argument("--tiles", type=int, default=12, help="frames on the contact sheet (default 12)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.preview import write_preview

    sheet, video = write_preview(args.seq_dir, tiles=args.tiles)
    print(f"wrote {sheet}\nwrote {video}")
    return 0
