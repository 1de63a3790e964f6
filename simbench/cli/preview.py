"""`simbench preview DIR [--track X.npz]`: a contact sheet and an MP4 of a sequence with its skeletons."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("preview", help="contact sheet PNG and MP4 with the ground-truth and / or a track's skeleton",
                       description="Write DIR/preview/contact_sheet.png and DIR/preview/preview.mp4: the frames "
                                   "of the sequence folder DIR with the ground-truth skeleton (gt.npz) and, with "
                                   "--track, the track's best mode over it and its other modes faintly "
                                   "(DIR/preview/<track>_contact_sheet.png, <track>.mp4; no gt.npz needed). "
                                   "Left limbs blue, right orange.")
    p.add_argument("seq_dir", help="sequence folder (generated, or imported with `simbench import`)")
    p.add_argument("--track", default=None, help="track.npz written by `simbench track` on DIR")
    p.add_argument("--tiles", type=int, default=12, help="frames on the contact sheet (default 12)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.generation.preview import write_preview

    sheet, video = write_preview(args.seq_dir, tiles=args.tiles, track=args.track)
    print(f"wrote {sheet}\nwrote {video}")
    return 0
