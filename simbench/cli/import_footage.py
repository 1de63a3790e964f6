"""`simbench import SOURCE --keypoints FILE --out DIR`: a user's footage as a sequence folder."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from simbench.formats.footage_defaults import (DEFAULT_BODY_MODEL, DEFAULT_CAMERA_HEIGHT_M, DEFAULT_FOVY_DEG, DEFAULT_FPS,
                                       KEYPOINT_FORMATS)
from tracker.skeleton import SKELETONS


def _four_numbers(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or values[0] <= 0 or values[1] <= 0:
        raise argparse.ArgumentTypeError(f"fx,fy,cx,cy in pixels (fx, fy > 0), got {text!r}")
    return values


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import", help="make a sequence folder from your own video or images and 2D keypoints",
                       description="Write the sequence folder DIR (frames/, meta.json, init.json) that "
                                   "`simbench track` accepts, from a video file or a folder of JPG/PNG images "
                                   "and the first frame's 2D keypoints (COCO JSON, OpenPose JSON or CSV clicks).")
    p.add_argument("source", help="video file (anything OpenCV opens) or folder of .jpg/.png images, sorted by name")
    p.add_argument("--keypoints", required=True,
                   help="first frame's 2D joints: COCO keypoints JSON (mmpose, Detectron2), OpenPose JSON "
                        "(file or folder), or CSV with header joint,x,y (the model's joint names)")
    p.add_argument("--keypoints-format", choices=KEYPOINT_FORMATS, default=None,
                   help="default: from the file (.csv: csv; JSON with 'people': openpose; other JSON: coco)")
    p.add_argument("--out", required=True, help="sequence folder to create")
    p.add_argument("--model", default=DEFAULT_BODY_MODEL, choices=sorted(SKELETONS),
                   help=f"body model to track (default {DEFAULT_BODY_MODEL})")
    p.add_argument("--fovy-deg", type=float, default=DEFAULT_FOVY_DEG,
                   help=f"vertical field of view in degrees (default {DEFAULT_FOVY_DEG:g}; ignored with --K)")
    p.add_argument("--K", type=_four_numbers, default=None, metavar="FX,FY,CX,CY", help="intrinsics in pixels")
    p.add_argument("--camera-height", type=float, default=DEFAULT_CAMERA_HEIGHT_M,
                   help=f"camera height above the floor in metres (default {DEFAULT_CAMERA_HEIGHT_M:g})")
    p.add_argument("--pitch-deg", type=float, default=0.0,
                   help="camera tilt downwards in degrees (default 0: a level view)")
    p.add_argument("--fps", type=float, default=None,
                   help=f"frame rate (default: the video's, or {DEFAULT_FPS:g} for an image folder)")
    p.add_argument("--max-frames", type=int, default=None, help="import at most this many frames")
    p.add_argument("--min-confidence", type=float, default=0.0,
                   help="a keypoint counts as observed when its confidence / visibility is above this (default 0)")
    p.add_argument("--click-noise-px", type=float, default=None,
                   help="standard deviation of the keypoints in pixels (default: the tracker's)")
    p.add_argument("--force", action="store_true", help="replace DIR if it is a sequence folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from simbench.cli import check_output_file
    from simbench.formats.footage import CameraSettings, import_footage
    from tracker.errors import InputError
    from tracker.sequence_input import META_FILE

    checks = [("--fovy-deg", args.fovy_deg, 0 < args.fovy_deg < 180, "degrees in (0, 180)"),
              ("--camera-height", args.camera_height, 0 < args.camera_height < 100, "metres in (0, 100)"),
              ("--pitch-deg", args.pitch_deg, -90 < args.pitch_deg < 90, "degrees in (-90, 90)"),
              ("--fps", args.fps, args.fps is None or 0 < args.fps <= 10_000, "frames per second in (0, 10000]"),
              ("--max-frames", args.max_frames, args.max_frames is None or args.max_frames >= 2, "an integer >= 2"),
              ("--click-noise-px", args.click_noise_px,
               args.click_noise_px is None or 0 <= args.click_noise_px < 1e3, "pixels in [0, 1000)")]
    for flag, value, ok, allowed in checks:
        if not ok or (isinstance(value, float) and not math.isfinite(value)):
            raise InputError(flag, flag, f"{allowed}, got {value}")
    out = Path(args.out)
    if out.exists() and not (args.force and (out / META_FILE).is_file()):
        raise InputError(out, "--out", "a folder that does not exist yet (--force replaces a sequence folder)")
    if not out.exists():
        check_output_file(out, "--out")
    camera = CameraSettings(fovy_deg=args.fovy_deg, K=args.K, height_m=args.camera_height, pitch_deg=args.pitch_deg)
    out = import_footage(args.source, args.keypoints, out, fmt=args.keypoints_format, body_model=args.model,
                         camera=camera, fps=args.fps, max_frames=args.max_frames,
                         min_confidence=args.min_confidence, click_noise_px=args.click_noise_px, force=args.force)
    print(f"wrote {out}")
    return 0
